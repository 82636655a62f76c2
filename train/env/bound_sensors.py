"""The tracking sensors, computed in numpy from bound MjData fields instead of by MuJoCo on every substep.

MuJoCo evaluates every sensor inside each ``mj_step``; the tracking env reads them once per policy step (4 substeps).
A backend that can hand out the MjData fields of many envs at once (``mujoco.batch``'s ``bind()``) can instead step a
model with sensors disabled (``mjDSBL_SENSOR``) and fill a ``sensordata``-shaped array from the fields, once per
policy step, so the env reads the same layout whatever the backend.

Supported sensors (what :func:`~g1stack.train.env.tracking_model.build_tracking_model` adds), each as MuJoCo defines it:

- ``framepos`` / ``framequat`` of an ``xbody`` with no reference frame: ``xpos`` / ``xquat`` of the body (m; w x y z);
- ``framelinvel`` / ``frameangvel`` of an ``xbody`` with no reference frame, world frame: ``mj_objectVelocity``, i.e.
  the body's ``cvel`` (angular rad/s; linear m/s at the subtree COM of its root) moved to the body origin:
  ``v = v_com − (xpos − subtree_com[root]) × ω``;
- ``subtreecom``: ``subtree_com`` of the body (m);
- ``contact`` between the world body and one robot body, ``data="found"``: here the number of that body's geoms in
  contact with the world's planes (MuJoCo counts contact points, and a capsule lying flat makes two; zero exactly
  when MuJoCo's count is zero, which is what the env reads: ``> 0.5``). A sphere or capsule touches a plane when its
  signed distance to it is at most the pair's margin, as ``mjc_PlaneSphere``/``mjc_PlaneCapsule`` decide, after
  MuJoCo's contype/conaffinity and exclude filters.

Every other sensor's columns are NaN, so code that reads one fails loudly instead of reading a stale value.
"""

from __future__ import annotations

import mujoco
import numpy as np

FIELDS: tuple[str, ...] = ("xpos", "xquat", "cvel", "subtree_com", "geom_xpos", "geom_xmat")
"""The MjData fields :meth:`BoundSensors.fill` reads, by name (``mujoco.batch.Batch.bind`` names)."""

_S = mujoco.mjtSensor
_XBODY, _BODY, _NONE = int(mujoco.mjtObj.mjOBJ_XBODY), int(mujoco.mjtObj.mjOBJ_BODY), int(mujoco.mjtObj.mjOBJ_UNKNOWN)
_PLANE, _SPHERE, _CAPSULE = (int(mujoco.mjtGeom.mjGEOM_PLANE), int(mujoco.mjtGeom.mjGEOM_SPHERE),
                             int(mujoco.mjtGeom.mjGEOM_CAPSULE))  # fmt: skip
_FOUND = 1 << 0


class BoundSensors:
    """Fills the supported sensors of ``model`` (see the module docstring) from bound MjData fields.

    Args:
        model: the model whose ``sensordata`` layout to fill (its sensors; it may be stepped with them disabled).

    Raises:
        ValueError: a supported contact sensor's body has a colliding geom other than a sphere or capsule, the world
            has a colliding geom other than a plane, or the model has ``<pair>`` elements: its contacts could not
            be decided exactly.
    """

    def __init__(self, model: mujoco.MjModel) -> None:
        self.nsensordata = int(model.nsensordata)
        kinds = {"pos": [], "quat": [], "linvel": [], "angvel": [], "com": [], "contact": []}
        for s in range(model.nsensor):
            t, adr = int(model.sensor_type[s]), int(model.sensor_adr[s])
            obj, objtype = int(model.sensor_objid[s]), int(model.sensor_objtype[s])
            plain_frame = objtype == _XBODY and int(model.sensor_reftype[s]) in (_NONE, -1)
            if t == _S.mjSENS_FRAMEPOS and plain_frame:
                kinds["pos"].append((adr, obj))
            elif t == _S.mjSENS_FRAMEQUAT and plain_frame:
                kinds["quat"].append((adr, obj))
            elif t == _S.mjSENS_FRAMELINVEL and plain_frame:
                kinds["linvel"].append((adr, obj))
            elif t == _S.mjSENS_FRAMEANGVEL and plain_frame:
                kinds["angvel"].append((adr, obj))
            elif t == _S.mjSENS_SUBTREECOM:
                kinds["com"].append((adr, obj))
            elif t == _S.mjSENS_CONTACT and (body := self._contact_body(model, s)) is not None:
                kinds["contact"].append((adr, body))
        self.supported = np.zeros(self.nsensordata, dtype=bool)
        """Columns this class fills; the others are NaN. Shape: (nsensordata,)."""

        def columns(items: list[tuple[int, int]], dim: int) -> tuple[np.ndarray, np.ndarray]:
            """Columns of one sensor kind, (k, dim), and its objects, (k,)."""
            adr = np.array([a for a, _ in items], dtype=np.intp).reshape(-1, 1) + np.arange(dim)
            self.supported[adr.ravel()] = True
            return adr, np.array([o for _, o in items], dtype=np.intp)

        def block(items: list[tuple[int, int]], dim: int) -> tuple[slice | np.ndarray, np.ndarray]:
            """As ``columns``, but a kind laid out as one contiguous run (the tracking model's kind-major order)
            becomes a slice, written as one block instead of scattered (``_put``)."""
            adr, obj = columns(items, dim)
            flat = adr.ravel()
            if flat.size and np.array_equal(flat, np.arange(flat[0], flat[0] + flat.size)):
                return slice(int(flat[0]), int(flat[0]) + flat.size), obj
            return adr, obj

        self._pos = block(kinds["pos"], 3)
        self._quat = block(kinds["quat"], 4)
        self._linvel = block(kinds["linvel"], 3)
        self._angvel = block(kinds["angvel"], 3)
        self._com = block(kinds["com"], 3)
        self._linvel_root = np.asarray(model.body_rootid, dtype=np.intp)[self._linvel[1]]
        contact_cols, contact_bodies = columns(kinds["contact"], 1)
        self._contact_cols = contact_cols[:, 0]
        self._unsupported = np.flatnonzero(~self.supported)
        self._setup_contacts(model, contact_bodies)

    # -- contacts -------------------------------------------------------------------------------------------------

    @staticmethod
    def _contact_body(model: mujoco.MjModel, s: int) -> int | None:
        """The robot body of a supported contact sensor (world vs one body, ``found``, one netforce match), or
        None: an unsupported contact sensor (its columns stay NaN)."""
        objtype, reftype = int(model.sensor_objtype[s]), int(model.sensor_reftype[s])
        obj, ref = int(model.sensor_objid[s]), int(model.sensor_refid[s])
        data, reduce, num = (int(x) for x in model.sensor_intprm[s, :3])
        if objtype != _BODY or reftype != _BODY or 0 not in (obj, ref) or data != _FOUND or num != 1 or reduce == 0:
            return None
        return ref if obj == 0 else obj

    def _setup_contacts(self, model: mujoco.MjModel, bodies: np.ndarray) -> None:
        """For each contact sensor's body: its (sphere or capsule) geoms that can touch a world plane."""
        if model.npair:
            raise ValueError("the model has <pair> elements; the contact emulation only knows the automatic contacts")
        ct, ca = model.geom_contype, model.geom_conaffinity
        world = np.flatnonzero((model.geom_bodyid == 0) & ((ct != 0) | (ca != 0)))
        if np.any(model.geom_type[world] != _PLANE):
            raise ValueError("the world has colliding geoms other than planes; the contact emulation knows only planes")
        if model.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_CONTACT):
            world = world[:0]  # no contacts at all
        excluded = {(int(model.exclude_signature[e]) >> 16, int(model.exclude_signature[e]) & 0xFFFF)
                    for e in range(model.nexclude)}  # fmt: skip
        geom, plane, sensor = [], [], []
        for k, body in enumerate(bodies):
            if (0, int(body)) in excluded or (int(body), 0) in excluded:
                continue
            for g in np.flatnonzero(model.geom_bodyid == body):
                for p in world:
                    if not ((ct[g] & ca[p]) or (ct[p] & ca[g])):
                        continue
                    if int(model.geom_type[g]) not in (_SPHERE, _CAPSULE):
                        raise ValueError(
                            f"geom {g} of body {body} is neither a sphere nor a capsule; the contact emulation "
                            "cannot decide its contacts exactly"
                        )
                    geom.append(g)
                    plane.append(p)
                    sensor.append(k)
        self._geoms = np.array(geom, dtype=np.intp)
        self._planes = np.array(plane, dtype=np.intp)
        self._pair_sensor = np.array(sensor, dtype=np.intp)
        # World geoms never move: each pair's plane normal (its z axis) and offset along it are constants.
        plane_mat = np.zeros((self._planes.size, 9))
        for k, p in enumerate(self._planes):
            mujoco.mju_quat2Mat(plane_mat[k], model.geom_quat[p])
        self._normal = plane_mat[:, 2::3].copy()  # (pairs, 3)
        self._offset = np.einsum("pk,pk->p", model.geom_pos[self._planes], self._normal)
        self._xpos_cols = (self._geoms[:, None] * 3 + np.arange(3)).ravel()  # into geom_xpos (n, ngeom·3)
        self._axis_cols = (self._geoms[:, None] * 9 + np.array([2, 5, 8])).ravel()  # z column of geom_xmat
        self._radius = model.geom_size[self._geoms, 0].copy()
        self._halflen = np.where(model.geom_type[self._geoms] == _CAPSULE, model.geom_size[self._geoms, 1], 0.0)
        self._margin = np.maximum(model.geom_margin[self._geoms], model.geom_margin[self._planes])
        self._num_contact_sensors = len(bodies)
        self._pair_to_sensor = np.zeros((self._geoms.size, len(bodies)))
        """1 where geom–plane pair p belongs to contact sensor k. Shape: (pairs, sensors)."""
        self._pair_to_sensor[np.arange(self._geoms.size), self._pair_sensor] = 1.0

    # -- filling --------------------------------------------------------------------------------------------------

    def fill(self, fields: dict[str, np.ndarray], out: np.ndarray, rows: np.ndarray | slice = slice(None)) -> None:
        """Write the supported sensors of the envs ``rows`` into ``out`` (NaN elsewhere).

        Args:
            fields: the bound fields named in :data:`FIELDS`, each (num_envs, ...) as ``Batch.bind`` returns them.
            out: the sensordata array to fill. Shape: (num_envs, nsensordata).
            rows: the envs to fill (default all).
        """
        xpos, xquat, cvel = fields["xpos"][rows], fields["xquat"][rows], fields["cvel"][rows]
        com = fields["subtree_com"][rows]
        view = isinstance(rows, slice)
        o = out[rows] if view else np.empty((xpos.shape[0], self.nsensordata))  # a view, or a buffer put back
        o[:, self._unsupported] = np.nan
        adr, obj = self._pos
        _put(o, adr, xpos[:, obj])
        adr, obj = self._quat
        _put(o, adr, xquat[:, obj])
        adr, obj = self._angvel
        _put(o, adr, cvel[:, obj, :3])
        adr, obj = self._linvel
        w, v = cvel[:, obj, :3], cvel[:, obj, 3:]
        r = xpos[:, obj] - com[:, self._linvel_root]
        lin = np.empty_like(v)
        # v − r × ω, component by component as mju_cross writes it (mju_transformSpatial); np.cross is slower
        lin[..., 0] = v[..., 0] - (r[..., 1] * w[..., 2] - r[..., 2] * w[..., 1])
        lin[..., 1] = v[..., 1] - (r[..., 2] * w[..., 0] - r[..., 0] * w[..., 2])
        lin[..., 2] = v[..., 2] - (r[..., 0] * w[..., 1] - r[..., 1] * w[..., 0])
        _put(o, adr, lin)
        adr, obj = self._com
        _put(o, adr, com[:, obj])
        if self._num_contact_sensors:
            o[:, self._contact_cols] = self._contacts(fields["geom_xpos"][rows], fields["geom_xmat"][rows])
        if not view:
            out[rows] = o

    def _contacts(self, geom_xpos: np.ndarray, geom_xmat: np.ndarray) -> np.ndarray:
        """Per env and contact sensor: how many of the body's geoms touch a world plane. Shape: (n, sensors)."""
        if self._geoms.size == 0:
            return np.zeros((geom_xpos.shape[0], self._num_contact_sensors))
        n = geom_xpos.shape[0]
        pairs = self._geoms.size
        pos = geom_xpos.reshape(n, -1)[:, self._xpos_cols].reshape(n, pairs, 3)
        axis = geom_xmat.reshape(n, -1)[:, self._axis_cols].reshape(n, pairs, 3)  # the geom's z axis
        height = (pos * self._normal).sum(axis=2) - self._offset  # signed distance of the centre to the plane, m
        # A capsule's lower end sphere is the nearer one: |axis·n|·halflength below its centre.
        dist = height - np.abs((axis * self._normal).sum(axis=2)) * self._halflen - self._radius
        return (dist <= self._margin).astype(np.float64) @ self._pair_to_sensor


def _put(out: np.ndarray, adr: slice | np.ndarray, values: np.ndarray) -> None:
    """``out[:, adr] = values`` for values (n, k, dim): a block copy when ``adr`` is a slice, else a scatter."""
    if isinstance(adr, slice):
        out[:, adr] = values.reshape(values.shape[0], -1)
    else:
        out[:, adr] = values
