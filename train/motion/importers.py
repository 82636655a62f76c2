"""Importers (and the matching writers) for the motion files other G1 stacks use.

- **G1 CSV** (Unitree / LAFAN1 retargeting, mjlab docs): one frame per line, 36 comma-separated numbers: root
  x, y, z (m), root quaternion **x, y, z, w**, then the 29 joint angles (rad) in SDK motor-slot order; 30 fps; no
  header (a first line that is not numbers is skipped as one). Imported quaternions are converted to (w, x, y, z)
  and normalised; velocities come from finite differences, bodies from forward kinematics.
- **BeyondMimic / mjlab NPZ**: keys ``fps`` [1], ``joint_pos`` / ``joint_vel`` (T, 29), ``body_pos_w`` (T, B, 3),
  ``body_quat_w`` (T, B, 4, wxyz), ``body_lin_vel_w``, ``body_ang_vel_w`` (T, B, 3); optional ``joint_names`` and
  ``body_names``. BeyondMimic (Isaac Lab) stores bodies and joints breadth-first, mjlab depth-first (MuJoCo order),
  and neither file says which: a positional guess silently trains on the wrong bodies (mjlab #777). So bodies and
  joints are matched by NAME: the file's names, else names the caller gives (a list, or the presets ``"isaac"`` /
  ``"mujoco"``), else the import is refused. After matching, the bodies are checked against forward kinematics of
  the file's root and joints, which catches a wrong list too. The holosoma variant (``joint_pos`` (T, 7 + J) with
  the root pose in front, a ``world`` body first) is recognised.

Every importer returns a :class:`~g1stack.contract.motion.MotionClip` with joints in the robot's canonical order and
bodies in MuJoCo order. pure numpy + mujoco.
"""

from __future__ import annotations

import hashlib
import itertools
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from g1stack.contract.dataclass_io import parse_float
from g1stack.contract.errors import JointMapError
from g1stack.contract.g1_constants import G1_JOINT_NAMES_SDK_ORDER
from g1stack.contract.joint_map import JointMap
from g1stack.contract.motion import (
    MotionClip,
    MotionError,
    angular_velocity,
    clip_from_positions,
    finite_difference,
    load_motion,
    quat_normalize,
    read_npz,
    resample,
    write_npz,
)
from g1stack.sim.g1_model import ROOT_BODY
from g1stack.train.motion.fk import (
    DEFAULT_POS_TOL,
    DEFAULT_ROT_TOL,
    MotionKinematics,
    Progress,
    breadth_first_body_names,
    breadth_first_joint_names,
)

G1_CSV_FPS = 30.0
"""Frame rate of the common G1 CSV files (LAFAN1 retargeting), Hz."""

G1_CSV_COLUMNS: tuple[str, ...] = (
    "root_x", "root_y", "root_z", "root_qx", "root_qy", "root_qz", "root_qw", *G1_JOINT_NAMES_SDK_ORDER,
)  # fmt: skip
"""The 36 columns of a G1 CSV line, in order (root position m, root quaternion xyzw, joints rad in SDK order)."""

CSV_QUAT_TOL = 1e-2
"""A CSV quaternion may be this far from unit norm (values printed with few digits); it is then normalised."""

NAME_PRESETS = ("isaac", "mujoco")
"""Named body/joint orders: ``isaac`` = breadth-first (BeyondMimic, Isaac Lab), ``mujoco`` = depth-first (mjlab)."""

FORMATS = ("csv", "npz")


class MotionImportError(MotionError):
    """A file cannot be imported; the message names the file and the line, frame, column, key or body."""


def sha256_file(path: str | os.PathLike[str]) -> str:
    """SHA-256 of a file's bytes, 64 hex digits."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _finish(clip: MotionClip, kin: MotionKinematics, fps_out: float | None, progress: Progress | None) -> MotionClip:
    """Resample (positions lerp/slerp, velocities by finite differences) and refill bodies from FK when asked."""
    if fps_out is None or math.isclose(fps_out, clip.fps, rel_tol=1e-12):
        return clip
    return kin.fill_bodies(resample(clip, fps_out), clip.body_names or None, progress=progress)


# -- G1 CSV -------------------------------------------------------------------------------------------------------


def read_g1_csv(
    path: str | os.PathLike[str], *, quat_tol: float = CSV_QUAT_TOL
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Parse a G1 CSV: ``(root_pos (T, 3) m, root_quat (T, 4) unit (w, x, y, z), joint_pos (T, 29) rad, SDK order)``.

    Raises MotionImportError naming the line (1-based) and column for a wrong column count, a value that is not a
    number or not finite, or a quaternion too far from unit norm; and for fewer than 2 frames.
    """
    path = Path(path)
    rows: list[list[float]] = []
    lines: list[int] = []
    with open(path, encoding="utf-8") as f:
        for number, line in enumerate(f, start=1):
            text = line.strip()
            if not text:
                continue
            fields = [v.strip() for v in text.split(",")]
            try:
                values = [float(v) for v in fields]
            except ValueError:
                if not rows and number == 1:
                    continue  # a header line
                bad = next(i for i, v in enumerate(fields) if parse_float(v) is None)
                raise MotionImportError(
                    "csv", f"{path.name} line {number}, column {bad + 1}: {fields[bad]!r} is not a number"
                ) from None
            if len(values) != len(G1_CSV_COLUMNS):
                raise MotionImportError(
                    "csv",
                    f"{path.name} line {number}: {len(values)} columns, expected {len(G1_CSV_COLUMNS)} (root x y z, "
                    "quaternion x y z w, then the 29 joint angles in SDK order)",
                )
            rows.append(values)
            lines.append(number)
    if len(rows) < 2:
        raise MotionImportError("csv", f"{path.name}: {len(rows)} frame(s); a motion needs at least 2")
    data = np.array(rows, dtype=np.float64)
    bad = ~np.isfinite(data)
    if bad.any():
        frame, col = (int(i) for i in np.argwhere(bad)[0])
        raise MotionImportError(
            "csv",
            f"{path.name} line {lines[frame]} (frame {frame}), column {col + 1} ({G1_CSV_COLUMNS[col]}): "
            f"not finite ({data[frame, col]!r})",
        )
    xyzw = data[:, 3:7]
    norm = np.linalg.norm(xyzw, axis=1)
    off = np.abs(norm - 1.0)
    if off.max() > quat_tol:
        frame = int(np.argmax(off))
        raise MotionImportError(
            "csv",
            f"{path.name} line {lines[frame]} (frame {frame}): the root quaternion (columns 4–7, x y z w) has norm "
            f"{norm[frame]:.4g}, not 1",
        )
    wxyz = np.concatenate([xyzw[:, 3:4], xyzw[:, :3]], axis=1)  # xyzw → wxyz (BeyondMimic: [3, 0, 1, 2])
    return data[:, :3].copy(), quat_normalize(wxyz), data[:, 7:].copy()


def import_g1_csv(
    path: str | os.PathLike[str],
    kin: MotionKinematics,
    *,
    fps: float = G1_CSV_FPS,
    fps_out: float | None = None,
    source: str | None = None,
    progress: Progress | None = None,
) -> MotionClip:
    """A clip from a G1 CSV at ``fps`` (default 30): velocities by finite differences, every model body from FK.

    ``fps_out`` resamples (lerp/slerp; e.g. 50 for 50 Hz training). ``source`` defaults to the file name and hash.
    """
    path = Path(path)
    root_pos, root_quat, joint_pos = read_g1_csv(path)
    if source is None:
        source = f"G1 CSV {path.name} (sha256 {sha256_file(path)}, {fps:g} fps, xyzw → wxyz)"
    clip = clip_from_positions(fps, G1_JOINT_NAMES_SDK_ORDER, joint_pos, root_pos, root_quat, source=source)
    clip = clip.with_joint_order(kin.robot.joint_names) if kin.robot.joint_names != clip.joint_names else clip
    clip = kin.fill_bodies(clip, progress=progress)
    return _finish(clip, kin, fps_out, progress)


def write_g1_csv(clip: MotionClip, path: str | os.PathLike[str]) -> Path:
    """Write ``clip`` as a G1 CSV (36 columns, xyzw, SDK joint order) at the clip's own fps; exact float text
    (``repr``), so reading it back gives the same numbers. Needs all 29 G1 joints. Returns the path."""
    try:
        jmap = JointMap.between(clip.joint_names, G1_JOINT_NAMES_SDK_ORDER)
    except JointMapError as exc:
        raise MotionError("joint_names", f"a G1 CSV holds the 29 G1 joints: {exc}") from None
    q = clip.root_quat
    table = np.concatenate([clip.root_pos, q[:, 1:4], q[:, 0:1], jmap.apply(clip.joint_pos)], axis=1)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        for row in table.tolist():
            f.write(",".join(repr(v) for v in row) + "\n")
    os.replace(tmp, path)
    return path


# -- BeyondMimic / mjlab NPZ -----------------------------------------------------------------------------------------

_BM_KEYS = ("fps", "joint_pos", "joint_vel", "body_pos_w", "body_quat_w", "body_lin_vel_w", "body_ang_vel_w")


def resolve_names(spec: str | Sequence[str] | None, kind: str, kin: MotionKinematics) -> tuple[str, ...] | None:
    """Names from a preset (``"isaac"``, ``"mujoco"``), a comma-separated string or a sequence; None stays None.

    ``kind`` is ``"body"`` or ``"joint"``.
    """
    if spec is None:
        return None
    if isinstance(spec, str):
        preset = spec.strip().lower()
        if preset == "isaac":
            if kind == "body":
                return breadth_first_body_names(kin.model)
            return breadth_first_joint_names(kin.model, kin.robot)
        if preset == "mujoco":
            return kin.body_names if kind == "body" else kin.robot.joint_names
        return tuple(n.strip() for n in spec.split(",") if n.strip())
    return tuple(spec)


def _names_key(data: dict[str, np.ndarray], keys: Sequence[str], path: Path) -> tuple[str, ...] | None:
    for key in keys:
        if key in data:
            a = data[key]
            if a.ndim != 1 or a.dtype.kind not in "US":
                raise MotionImportError(key, f"{path.name}: {key} must be a 1-D string array, got {a.dtype} {a.shape}")
            return tuple(str(n.decode() if isinstance(n, bytes) else n) for n in a.tolist())
    return None


def _order_error(path: Path, what: str, flag: str) -> MotionImportError:
    plural = {"body": "bodies", "joint": "joints"}[what]
    return MotionImportError(
        f"{what}_names",
        f"{path.name} has no {what}_names, so its {what} order is unknown: BeyondMimic (Isaac Lab) stores {plural} "
        f"breadth-first, mjlab depth-first (MuJoCo order), and a wrong guess silently trains on the wrong {plural}. "
        f"Pass {flag} isaac (BeyondMimic), {flag} mujoco (mjlab) or the comma-separated names in the file's order.",
    )


def import_bm_npz(
    path: str | os.PathLike[str],
    kin: MotionKinematics,
    *,
    body_names: str | Sequence[str] | None = None,
    joint_names: str | Sequence[str] | None = None,
    allow_unknown_bodies: bool = False,
    check_fk: bool = True,
    pos_tol: float = DEFAULT_POS_TOL,
    rot_tol: float = DEFAULT_ROT_TOL,
    fps_out: float | None = None,
    source: str | None = None,
    progress: Progress | None = None,
) -> MotionClip:
    """A clip from a BeyondMimic / mjlab (/ holosoma) NPZ, bodies and joints matched by name.

    Names come from the file's ``body_names`` / ``joint_names`` keys, else from ``body_names`` / ``joint_names``
    (a preset ``"isaac"`` / ``"mujoco"``, a comma-separated string or a list, in the file's order); a file without
    them and no names given is refused (MotionImportError naming the key). Names given for a file that has its own
    must agree with them. Bodies the G1 model lacks are refused unless ``allow_unknown_bodies`` (then dropped;
    ``world`` is always dropped). The root pose is the ``pelvis`` body's (or the holosoma root columns); root
    velocities are finite differences of it; joint and body velocities are the file's. With ``check_fk``, bodies
    farther than ``pos_tol`` m / ``rot_tol`` rad from FK of the root and joints refuse the import (a wrong order).
    """
    path = Path(path)
    data = read_npz(path)
    if "format_version" in data:
        return _finish(load_motion(path), kin, fps_out, progress)  # already a g1stack file
    missing = [k for k in _BM_KEYS if k not in data]
    if missing:
        raise MotionImportError(missing[0], f"{path.name} has no {missing} (keys: {sorted(data)})")

    file_bodies = _names_key(data, ("body_names",), path)
    file_joints = _names_key(data, ("joint_names", "dof_names"), path)
    given_bodies = resolve_names(body_names, "body", kin)
    given_joints = resolve_names(joint_names, "joint", kin)
    for what, from_file, given in (("body", file_bodies, given_bodies), ("joint", file_joints, given_joints)):
        if from_file is not None and given is not None and tuple(given) != tuple(from_file):
            raise MotionImportError(
                f"{what}_names",
                f"{path.name} names its {what} order itself ({list(from_file)[:4]}…); the {what} names given disagree "
                f"({list(given)[:4]}…). Leave them out: names are only needed for files without them.",
            )
    bodies = file_bodies if file_bodies is not None else given_bodies
    joints = file_joints if file_joints is not None else given_joints
    if bodies is None:
        raise _order_error(path, "body", "--body-names")
    if joints is None:
        raise _order_error(path, "joint", "--joint-names")

    if source is None:
        source = f"NPZ {path.name} (sha256 {sha256_file(path)}, {float(np.asarray(data['fps']).reshape(-1)[0]):g} fps)"

    def build(b_names: tuple[str, ...], j_names: tuple[str, ...]) -> MotionClip:
        return _bm_clip(data, path, b_names, j_names, kin=kin, allow_unknown_bodies=allow_unknown_bodies, source=source)

    clip = build(bodies, joints)
    if check_fk:
        report = kin.check(clip, pos_tol=pos_tol, rot_tol=rot_tol, progress=progress)
        if not report.ok:
            errors = [i for i in report.issues if i.severity == "error"]
            listed = "; ".join(i.message for i in errors[:3])
            # When the caller guessed an order, say which preset combination does fit (costs a few FK passes).
            hint = ""
            body_options = (
                [bodies] if file_bodies is not None else [resolve_names(p, "body", kin) for p in NAME_PRESETS]
            )
            joint_options = (
                [joints] if file_joints is not None else [resolve_names(p, "joint", kin) for p in NAME_PRESETS]
            )
            for (bi, b_names), (ji, j_names) in itertools.product(enumerate(body_options), enumerate(joint_options)):
                if (b_names, j_names) == (bodies, joints) or b_names is None or j_names is None:
                    continue
                try:
                    trial = build(b_names, j_names)
                except MotionError:
                    continue
                if kin.check(trial, pos_tol=pos_tol, rot_tol=rot_tol).ok:
                    flags = []
                    if file_bodies is None:
                        flags.append(f"--body-names {NAME_PRESETS[bi]}")
                    if file_joints is None:
                        flags.append(f"--joint-names {NAME_PRESETS[ji]}")
                    hint = f" The data matches forward kinematics with {' '.join(flags)}."
                    break
            raise MotionImportError(
                errors[0].field,
                f"{path.name}: the stored bodies do not match forward kinematics of the stored root and joints "
                f"({len(errors)} problem(s)): {listed}.{hint} Check the body and joint names/order; if they are right "
                "and the file comes from another G1 model, import with check_fk=False (--no-fk-check).",
            )
    return _finish(clip, kin, fps_out, progress)


def _bm_clip(
    data: dict[str, np.ndarray],
    path: Path,
    bodies: tuple[str, ...],
    joints: tuple[str, ...],
    *,
    kin: MotionKinematics,
    allow_unknown_bodies: bool,
    source: str,
) -> MotionClip:
    """The clip of a BM/mjlab/holosoma NPZ whose bodies and joints are ``bodies`` / ``joints`` (file order)."""
    fps_arr = np.asarray(data["fps"]).reshape(-1)
    if fps_arr.size != 1:
        raise MotionImportError("fps", f"{path.name}: fps must hold one number, got shape {data['fps'].shape}")
    fps = float(fps_arr[0])
    arrays = {k: np.asarray(data[k], dtype=np.float64) for k in _BM_KEYS[1:]}
    t = arrays["joint_pos"].shape[0] if arrays["joint_pos"].ndim == 2 else -1
    b = arrays["body_pos_w"].shape[1] if arrays["body_pos_w"].ndim == 3 else -1
    if len(bodies) != b:
        raise MotionImportError(
            "body_names",
            f"{path.name}: {len(bodies)} body names for {b} bodies in body_pos_w {arrays['body_pos_w'].shape}",
        )
    for key in _BM_KEYS[3:]:
        width = 4 if key == "body_quat_w" else 3
        if arrays[key].shape != (t, b, width):
            raise MotionImportError(key, f"{path.name}: {key} has shape {arrays[key].shape}, expected {(t, b, width)}")

    # Joints: plain (T, J), or holosoma's (T, 7 + J) with the root pose (xyz, wxyz) in front.
    j = len(joints)
    qpos, qvel = arrays["joint_pos"], arrays["joint_vel"]
    root_from_joints = qpos.ndim == 2 and qpos.shape[1] == j + 7
    if root_from_joints:
        root_pos, root_quat = qpos[:, :3], quat_normalize(qpos[:, 3:7])
        qpos = qpos[:, 7:]
        qvel = qvel[:, 6:] if qvel.ndim == 2 and qvel.shape[1] == j + 6 else qvel
    for key, a in (("joint_pos", qpos), ("joint_vel", qvel)):
        if a.shape != (t, j):
            raise MotionImportError(
                key, f"{path.name}: {key} has shape {a.shape}, expected ({t}, {j}) for {j} joint names"
            )

    # Bodies: drop the world and (if allowed) bodies the model lacks; keep the rest in MuJoCo order.
    known = set(kin.body_names)
    unknown = [n for n in bodies if n not in known and n != "world"]
    if unknown and not allow_unknown_bodies:
        raise MotionImportError(
            "body_names",
            f"{path.name}: bodies the G1 model does not have: {unknown} (allow_unknown_bodies / --drop-unknown-bodies "
            "drops them)",
        )
    keep = [n for n in kin.body_names if n in bodies]
    index = [bodies.index(n) for n in keep]
    if not root_from_joints:
        if ROOT_BODY not in bodies:
            raise MotionImportError("body_names", f"{path.name}: no {ROOT_BODY!r} body, so the root pose is unknown")
        r = bodies.index(ROOT_BODY)
        root_pos, root_quat = arrays["body_pos_w"][:, r], quat_normalize(arrays["body_quat_w"][:, r])
    dt = 1.0 / fps if fps > 0 else 1.0  # a bad fps is refused by MotionClip, naming it
    try:
        clip = MotionClip(
            fps=fps,
            joint_names=joints,
            joint_pos=qpos,
            joint_vel=qvel,
            root_pos=root_pos,
            root_quat=root_quat,
            root_lin_vel=finite_difference(root_pos, dt),
            root_ang_vel=angular_velocity(root_quat, dt),
            body_names=tuple(keep),
            body_pos_w=arrays["body_pos_w"][:, index],
            body_quat_w=arrays["body_quat_w"][:, index],
            body_lin_vel_w=arrays["body_lin_vel_w"][:, index],
            body_ang_vel_w=arrays["body_ang_vel_w"][:, index],
            source=source,
        )
    except MotionError as exc:
        raise MotionImportError(exc.field, f"{path.name}: {exc.message}") from None
    try:
        return clip.with_joint_order(kin.robot.joint_names)
    except JointMapError as exc:
        raise MotionImportError("joint_names", f"{path.name}: {exc}") from None


def export_bm_npz(
    clip: MotionClip,
    path: str | os.PathLike[str],
    kin: MotionKinematics,
    *,
    body_order: str | Sequence[str] = "isaac",
    joint_order: str | Sequence[str] = "isaac",
    with_names: bool = True,
) -> Path:
    """Write ``clip`` as a BeyondMimic/mjlab NPZ (keys ``fps``, ``joint_pos``, ``joint_vel``, ``body_*_w``) with
    bodies and joints in ``body_order`` / ``joint_order`` (presets ``"isaac"`` for BeyondMimic, ``"mujoco"`` for
    mjlab, or names). ``with_names`` adds ``body_names`` / ``joint_names`` (recommended: without them no reader can
    tell the order). Returns the path."""
    bodies = resolve_names(body_order, "body", kin)
    joints = resolve_names(joint_order, "joint", kin)
    assert bodies is not None and joints is not None
    ordered = clip.with_body_order(bodies).with_joint_order(joints)
    arrays: dict[str, np.ndarray] = {
        "fps": np.array([ordered.fps]),
        "joint_pos": ordered.joint_pos,
        "joint_vel": ordered.joint_vel,
        "body_pos_w": ordered.body_pos_w,  # type: ignore[dict-item]
        "body_quat_w": ordered.body_quat_w,  # type: ignore[dict-item]
        "body_lin_vel_w": ordered.body_lin_vel_w,  # type: ignore[dict-item]
        "body_ang_vel_w": ordered.body_ang_vel_w,  # type: ignore[dict-item]
    }
    if with_names:
        arrays["joint_names"] = np.array(ordered.joint_names, dtype=np.str_)
        arrays["body_names"] = np.array(ordered.body_names, dtype=np.str_)
    return write_npz(path, arrays)


# -- dispatch -----------------------------------------------------------------------------------------------------


OTHER_MODEL_POS_TOL = 0.02
"""m: how far a body both G1 descriptions share may sit from our FK of the file's joints (holosoma's G1 puts the
torso ~1 cm from ours: its waist links differ)."""


@dataclass(frozen=True)
class OtherModelReport:
    """What ``import_other_model_npz`` dropped and how far the shared bodies were from our forward kinematics."""

    dropped_bodies: tuple[str, ...]
    """Bodies of the file's model that ours lacks (``world`` not counted)."""
    shared_bodies: tuple[str, ...]
    """Bodies both models have, sorted by position error, worst first."""
    pos_err_m: tuple[float, ...]
    """Largest position error over the frames of each shared body, m (shared_bodies order)."""
    rot_err_rad: tuple[float, ...]
    """Largest orientation error of each shared body, rad."""


def import_other_model_npz(
    path: str | os.PathLike[str],
    kin: MotionKinematics,
    *,
    pos_tol: float = OTHER_MODEL_POS_TOL,
    rot_tol: float = DEFAULT_ROT_TOL,
    fps_out: float | None = None,
    source: str | None = None,
    progress: Progress | None = None,
) -> tuple[MotionClip, OtherModelReport]:
    """A G1 motion recorded on another G1 description (holosoma's, with its contour, sphere and intermediate links
    and a ``world`` body): the root and joint trajectory is the truth.

    The file must name its bodies and joints. Bodies our model lacks are dropped (the report names them); the
    bodies both models share are compared with our FK of the file's root and joints, and the import is refused
    naming the first body beyond ``pos_tol`` m / ``rot_tol`` rad; the clip's bodies are then our FK, all of them.
    """
    path = Path(path)
    data = read_npz(path)
    missing = [k for k in _BM_KEYS if k not in data]
    if missing:
        raise MotionImportError(missing[0], f"{path.name} has no {missing} (keys: {sorted(data)})")
    bodies = _names_key(data, ("body_names",), path)
    joints = _names_key(data, ("joint_names", "dof_names"), path)
    if bodies is None or joints is None:
        raise MotionImportError(
            "body_names" if bodies is None else "joint_names",
            f"{path.name}: a motion from another G1 description must name its bodies and joints (body_names, "
            "joint_names): their order is the other model's",
        )
    if source is None:
        fps = float(np.asarray(data["fps"]).reshape(-1)[0])
        source = f"NPZ {path.name} (another G1 description; sha256 {sha256_file(path)}, {fps:g} fps)"
    clip = _bm_clip(data, path, bodies, joints, kin=kin, allow_unknown_bodies=True, source=source)
    known = set(kin.body_names)
    dropped = tuple(n for n in bodies if n not in known and n != "world")
    report = kin.check(clip, pos_tol=pos_tol, rot_tol=rot_tol, progress=progress)
    errors = [i for i in report.issues if i.severity == "error"]
    if errors:
        raise MotionImportError(
            errors[0].field,
            f"{path.name}: the bodies both G1 descriptions share disagree with forward kinematics of the file's root "
            f"and joints ({len(errors)} problem(s)): {'; '.join(i.message for i in errors[:3])}",
        )
    order = np.argsort(-report.pos_err, kind="stable")
    summary = OtherModelReport(
        dropped_bodies=dropped,
        shared_bodies=tuple(report.body_names[i] for i in order),
        pos_err_m=tuple(float(report.pos_err[i]) for i in order),
        rot_err_rad=tuple(float(report.rot_err[i]) for i in order),
    )
    truth = kin.fill_bodies(clip.replace(body_names=(), body_pos_w=None, body_quat_w=None, body_lin_vel_w=None,
                                         body_ang_vel_w=None))  # fmt: skip
    return _finish(truth, kin, fps_out, progress), summary


def import_motion(path: str | os.PathLike[str], fmt: str, kin: MotionKinematics, **options: object) -> MotionClip:
    """``import_g1_csv`` for ``fmt="csv"``, ``import_bm_npz`` for ``"npz"`` (options passed on)."""
    if fmt == "csv":
        return import_g1_csv(path, kin, **options)  # type: ignore[arg-type]
    if fmt == "npz":
        return import_bm_npz(path, kin, **options)  # type: ignore[arg-type]
    raise ValueError(f"unknown motion format {fmt!r}; known: {', '.join(FORMATS)}")
