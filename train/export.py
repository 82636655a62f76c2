"""Export a trained actor to ONNX with its PolicySpec inside, and write its reference motion beside it.

The graph is built directly from the parameters with ``onnx.helper`` (no ``torch.onnx`` exporter: its output and
its very API change across torch versions). It computes exactly what the torch actor computes, in float32::

    obs (batch, obs.dim) ─ Sub(mean) ─ Div(std + eps) ─ Gemm(W₀, b₀, transB=1) ─ Elu ─ … ─ Gemm(Wₖ, bₖ) ─ actions
                                                                                         (batch, num_actions)

- The normaliser ``y = (x − mean) / (std + eps)`` becomes one Sub and one Div by the *denominator* ``std + eps``,
  computed by torch in the normaliser's own dtype, so the normalised observation is bit-identical to torch's.
- ``torch.nn.Linear`` (``y = x·Wᵀ + b``) becomes ``Gemm(x, W, b, transB=1)`` with W stored as torch stores it,
  ``(out_features, in_features)``; ELU (its alpha), ReLU and Tanh become Elu, Relu and Tanh; Identity is skipped.
  Any other module (dropout, layer norm, a subclass of Linear with its own ``forward``) is refused: exporting
  something that computes differently from training would be silent and dangerous on a robot.
- The batch dimension is dynamic (``"batch"``); input and output names come from the spec (``"obs"`` /
  ``"actions"``); opset 17, IR 8 (as ``g1stack.deploy.standing_policy``, readable by onnxruntime ≥ 1.18).
- The PolicySpec goes into ``metadata_props`` via ``g1stack.contract.metadata`` (deploy reads it back with
  ``policy_spec_from_metadata`` and refuses to arm on any mismatch).
- ``onnx.checker`` (with shape inference) runs before the file is written, and the write is atomic (temp file in
  the same folder, fsync, ``os.replace``): a daemon watching the folder never sees half a model.

A tracking policy also needs its reference clip next to the ONNX file: ``write_motion_for_policy`` writes
``<motion_id>.npz`` and returns the ``MotionRef`` to put into the spec *before* exporting::

    path, ref = write_motion_for_policy(clip, run_dir / "export", "walk_01", anchor_body="torso_link")
    spec = dataclasses.replace(spec, motion=ref)
    export_actor_critic(ac, spec, run_dir / "export" / "policy.onnx")
"""

from __future__ import annotations

import hashlib
import os
import secrets
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import onnx
import torch
from onnx import TensorProto, helper, numpy_helper

from g1stack.contract.errors import G1StackError
from g1stack.contract.metadata import policy_spec_to_metadata
from g1stack.contract.motion import MotionClip, save_motion
from g1stack.contract.policy_spec import MotionRef, PolicySpec
from g1stack.version import __version__

OPSET = 17
"""ONNX opset of the exported models (the same as ``g1stack.deploy.standing_policy.OPSET``)."""
IR_VERSION = 8
"""ONNX IR version: readable by every onnxruntime g1stack supports (>= 1.18)."""

BATCH_DIM = "batch"
"""Name of the dynamic batch dimension of the graph input and output."""

SUPPORTED_LAYERS = ("Linear", "ELU", "ReLU", "Tanh", "Identity")
"""``torch.nn`` modules the exporter translates (exact types; nested ``Sequential`` is flattened)."""

VERIFY_BATCH = 64
"""Observations ``export_actor_critic`` runs through torch and onnxruntime to check the export."""
VERIFY_ATOL = 1e-4
"""Largest |onnx − torch| action difference ``export_actor_critic`` accepts, action units (plus VERIFY_RTOL·|a|).
float32 summation order alone gives 9.5e-7 (measured: 151→1024→512→29 ELU actor, |a| ≤ 3.3); a wrong layer O(0.1)."""
VERIFY_RTOL = 1e-4
"""Relative part of the verification tolerance, dimensionless."""


class ExportError(G1StackError, ValueError):
    """The actor, its normaliser or the motion cannot be exported as asked (unsupported layer, wrong shape, NaN)."""


# -- the actor graph -----------------------------------------------------------------------------------------------


def _flatten(module: torch.nn.Module, prefix: str) -> Iterator[tuple[str, torch.nn.Module]]:
    """The leaf modules of nested Sequentials, in call order, with their dotted names (``"0"``, ``"2.1"``)."""
    for name, child in module.named_children():
        label = f"{prefix}{name}"
        if type(child) is torch.nn.Sequential:
            yield from _flatten(child, f"{label}.")
        else:
            yield label, child


def _float32(name: str, tensor: torch.Tensor) -> np.ndarray:
    """A parameter as a float32 numpy array; ExportError when it holds NaN or infinity (a diverged run)."""
    out = tensor.detach().to(device="cpu", dtype=torch.float32).numpy().copy()
    if not np.all(np.isfinite(out)):
        bad = int(np.count_nonzero(~np.isfinite(out)))
        raise ExportError(f"{name} holds {bad} NaN or infinite value(s); the run diverged, refusing to export it")
    return out


def _vector(label: str, value: np.ndarray | torch.Tensor, dim: int) -> np.ndarray:
    """A normaliser vector as float32, checked to be ``(dim,)`` and finite."""
    if isinstance(value, torch.Tensor):
        value = value.detach().to(device="cpu", dtype=torch.float64).numpy()
    a = np.asarray(value)
    if a.dtype.kind not in "fiu":
        raise ExportError(f"{label} must hold numbers, got dtype {a.dtype}")
    if a.ndim == 2 and a.shape[0] == 1:  # (1, dim), as some normalisers keep their buffers
        a = a[0]
    if a.shape != (dim,):
        raise ExportError(f"{label} has shape {a.shape}, expected ({dim},) = (spec.obs.dim,)")
    return _float32(label, torch.from_numpy(np.ascontiguousarray(a)))


def _layer_nodes(
    actor: torch.nn.Sequential, spec: PolicySpec, first_input: str
) -> tuple[list[onnx.NodeProto], list[onnx.TensorProto], list[str], str]:
    """Nodes and initializers of the MLP, a one-line description per layer, and the name of the last value."""
    if not isinstance(actor, torch.nn.Sequential):
        raise ExportError(f"actor must be a torch.nn.Sequential, got {type(actor).__name__}")
    layers = list(_flatten(actor, ""))
    nodes: list[onnx.NodeProto] = []
    inits: list[onnx.TensorProto] = []
    described: list[str] = []
    prev, width, num_linear = first_input, spec.obs.dim, 0
    for label, m in layers:
        kind = type(m)
        out = f"layer{label}"
        if kind is torch.nn.Linear:
            if m.in_features != width:
                what = "spec.obs.dim" if num_linear == 0 else "the previous Linear's out_features"
                raise ExportError(
                    f"actor layer {label} (Linear {m.in_features}→{m.out_features}) takes {m.in_features} inputs "
                    f"but {what} is {width}"
                )
            w = _float32(f"actor layer {label} weight", m.weight)
            inits.append(numpy_helper.from_array(w, f"{out}.weight"))
            inputs = [prev, f"{out}.weight"]
            if m.bias is not None:
                inits.append(numpy_helper.from_array(_float32(f"actor layer {label} bias", m.bias), f"{out}.bias"))
                inputs.append(f"{out}.bias")
            # Gemm: Y = X · Bᵀ + C with B = W (out, in), exactly torch's x·Wᵀ + b.
            nodes.append(helper.make_node("Gemm", inputs, [out], name=f"linear{label}", transB=1))
            described.append(f"Gemm {m.in_features}→{m.out_features}")
            width, num_linear = m.out_features, num_linear + 1
        elif kind is torch.nn.ELU:
            nodes.append(helper.make_node("Elu", [prev], [out], name=f"elu{label}", alpha=float(m.alpha)))
            described.append("Elu" if m.alpha == 1.0 else f"Elu(alpha={m.alpha!r})")
        elif kind is torch.nn.ReLU:
            nodes.append(helper.make_node("Relu", [prev], [out], name=f"relu{label}"))
            described.append("Relu")
        elif kind is torch.nn.Tanh:
            nodes.append(helper.make_node("Tanh", [prev], [out], name=f"tanh{label}"))
            described.append("Tanh")
        elif kind is torch.nn.Identity:
            continue
        else:
            raise ExportError(
                f"actor layer {label} ({kind.__name__}: {m!r}) is not supported by the ONNX exporter; "
                f"supported modules: {', '.join(SUPPORTED_LAYERS)} (exact types)"
            )
        prev = out
    if num_linear == 0:
        raise ExportError("actor has no Linear layer; it must map spec.obs.dim observations to actions")
    if width != spec.action.num_actions:
        raise ExportError(
            f"actor outputs {width} values but spec.action.num_actions is {spec.action.num_actions} "
            f"(joints {list(spec.action.joint_names)[:3]}…)"
        )
    return nodes, inits, described, prev


def _atomic_write(path: Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` via a unique temp file in the same folder, fsync and ``os.replace``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    try:
        with open(tmp, "xb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)  # a reader sees the old model or the whole new one, never half of it
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def export_onnx(
    actor: torch.nn.Sequential,
    spec: PolicySpec,
    path: str | os.PathLike[str],
    *,
    obs_mean: np.ndarray | None = None,
    obs_denominator: np.ndarray | None = None,
    name: str = "g1stack_policy",
) -> Path:
    """Write ``actions = actor((obs − obs_mean) / obs_denominator)`` to ``path`` as ONNX with ``spec`` inside.

    ``actor``: a Sequential of Linear, ELU, ReLU, Tanh (and Identity) modules, float32 in use (other float dtypes
    are cast to float32). ``obs_mean`` and ``obs_denominator`` (``std + eps`` of the normaliser, in observation
    units; must be > 0) are both given or both None (no normaliser). Shape: each ``(spec.obs.dim,)``.
    Graph input ``spec.onnx_input_name`` ``(batch, obs.dim)`` float32 → output ``spec.onnx_output_name``
    ``(batch, num_actions)`` float32, raw actions (deploy applies ``spec.action.decode``).

    Raises ExportError (a ValueError) naming the layer or array that does not fit. Returns the path written.
    """
    if not isinstance(spec, PolicySpec):
        raise ExportError(f"spec must be a PolicySpec, got {type(spec).__name__}")
    if (obs_mean is None) != (obs_denominator is None):
        raise ExportError("give both obs_mean and obs_denominator (a normaliser) or neither (no normaliser)")
    d = spec.obs.dim
    nodes: list[onnx.NodeProto] = []
    inits: list[onnx.TensorProto] = []
    described: list[str] = []
    first = spec.onnx_input_name
    if obs_mean is not None and obs_denominator is not None:
        mean = _vector("obs_mean", obs_mean, d)
        denominator = _vector("obs_denominator", obs_denominator, d)
        if not np.all(denominator > 0.0):
            j = int(np.argmin(denominator))
            raise ExportError(
                f"obs_denominator must be > 0 (std + eps of the normaliser), got {float(denominator[j])!r} at "
                f"observation column {j}"
            )
        inits += [numpy_helper.from_array(mean, "obs_mean"), numpy_helper.from_array(denominator, "obs_denominator")]
        nodes += [
            helper.make_node("Sub", [first, "obs_mean"], ["obs_centred"], name="normalize_sub"),
            helper.make_node("Div", ["obs_centred", "obs_denominator"], ["obs_normalized"], name="normalize_div"),
        ]
        described.append("Sub(mean) Div(std + eps)")
        first = "obs_normalized"
    layer_nodes, layer_inits, layer_text, last = _layer_nodes(actor, spec, first)
    nodes += layer_nodes
    inits += layer_inits
    described += layer_text
    nodes.append(helper.make_node("Identity", [last], [spec.onnx_output_name], name="actions"))
    graph = helper.make_graph(
        nodes,
        name,
        [helper.make_tensor_value_info(spec.onnx_input_name, TensorProto.FLOAT, [BATCH_DIM, d])],
        [helper.make_tensor_value_info(spec.onnx_output_name, TensorProto.FLOAT, [BATCH_DIM, spec.action.num_actions])],
        initializer=inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)], producer_name="g1stack")
    model.ir_version = IR_VERSION
    model.producer_version = __version__
    model.doc_string = f"g1stack policy: {spec.onnx_input_name} → " + " → ".join(described)
    for key, value in policy_spec_to_metadata(spec).items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.checker.check_model(model, full_check=True)  # full_check: also runs shape inference over the graph
    return _atomic_write(Path(path), model.SerializeToString())


# -- ActorCritic ---------------------------------------------------------------------------------------------------


def normalizer_arrays(normalizer: torch.nn.Module) -> tuple[np.ndarray, np.ndarray] | None:
    """``(mean, std + eps)`` of an observation normaliser as float32, or None for ``torch.nn.Identity``.

    The normaliser computes ``(x − mean) / (std + eps)`` with buffers ``mean`` and ``std`` and a float ``eps``
    (``g1stack.train.ppo.normalizer.EmpiricalNormalizer``). ``std + eps`` is added by torch in the buffers' dtype,
    as the normaliser's forward does. Shape: each ``(obs_dim,)``.
    """
    if type(normalizer) is torch.nn.Identity:
        return None
    missing = [a for a in ("mean", "std", "eps") if not hasattr(normalizer, a)]
    if missing:
        raise ExportError(
            f"observation normaliser {type(normalizer).__name__} has no {missing}; expected buffers mean and std and "
            "a float eps (y = (x − mean) / (std + eps)), or torch.nn.Identity for none"
        )
    mean, std, eps = normalizer.mean, normalizer.std, normalizer.eps
    if not isinstance(mean, torch.Tensor) or not isinstance(std, torch.Tensor):
        raise ExportError(f"normaliser mean and std must be tensors, got {type(mean).__name__}, {type(std).__name__}")
    with torch.no_grad():
        denominator = std + float(eps)
    return _float32("normaliser mean", mean.reshape(-1)), _float32("normaliser std + eps", denominator.reshape(-1))


def export_actor_critic(
    ac: Any, spec: PolicySpec, path: str | os.PathLike[str], *, name: str = "g1stack_policy", verify: bool = True
) -> Path:
    """Export ``ac.actor`` with ``ac.actor_normalizer`` folded in (see ``export_onnx``); returns the path.

    ``ac``: a ``g1stack.train.ppo.networks.ActorCritic`` (or anything with those two attributes). With ``verify``
    (default), the written model is run with onnxruntime on ``VERIFY_BATCH`` observations drawn around the
    normaliser's statistics and compared with torch's ``ac.actor(ac.actor_normalizer(x))``;
    ExportError when an action differs by more than ``VERIFY_ATOL + VERIFY_RTOL·|a|``. The model is written under a
    temp name and moved to ``path`` only once verified: a model that computes something else than training never
    reaches a robot, and a failed check leaves the file already at ``path`` untouched.
    """
    for attr in ("actor", "actor_normalizer"):
        if not hasattr(ac, attr):
            raise ExportError(f"{type(ac).__name__} has no attribute {attr!r}; expected an ActorCritic")
    stats = normalizer_arrays(ac.actor_normalizer)
    mean, denominator = (None, None) if stats is None else stats
    final = Path(path)
    if not verify:
        return export_onnx(ac.actor, spec, final, obs_mean=mean, obs_denominator=denominator, name=name)
    # Staged beside the target and moved in only once verified: a failed check leaves the previous model in place.
    staged = final.with_name(f".{final.name}.{os.getpid()}.{secrets.token_hex(4)}.staged.onnx")
    try:
        export_onnx(ac.actor, spec, staged, obs_mean=mean, obs_denominator=denominator, name=name)
        _verify(ac, spec, staged, mean, denominator)
        os.replace(staged, final)
    finally:
        staged.unlink(missing_ok=True)
    return final


def _verify(ac: Any, spec: PolicySpec, path: Path, mean: np.ndarray | None, denominator: np.ndarray | None) -> None:
    """ExportError unless onnxruntime and torch give the same actions for the same raw observations."""
    import onnxruntime as ort  # lazily: only the check needs it

    rng = np.random.default_rng(0)
    d = spec.obs.dim
    z = rng.standard_normal((VERIFY_BATCH, d)) * 2.0  # ±2σ of the training distribution, and beyond
    obs = z if mean is None else mean + z * denominator  # type: ignore[operator]
    obs = obs.astype(np.float32)
    param = next(iter(ac.actor.parameters()))
    with torch.no_grad():
        # The training maths itself, not ActorCritic.inference_policy(): that folds the normaliser into the first
        # Linear, which rounds differently (W/s·x and W/s·m cancel in float32) and would blur the comparison.
        x = torch.from_numpy(obs).to(param.device, param.dtype)
        expected = ac.actor(ac.actor_normalizer(x)).detach().cpu().double().numpy()
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    (got,) = session.run([spec.onnx_output_name], {spec.onnx_input_name: obs})
    if got.shape != expected.shape:
        raise ExportError(f"the exported model gives actions of shape {got.shape}, torch {expected.shape}")
    err = np.abs(got.astype(np.float64) - expected)
    if np.any(err > VERIFY_ATOL + VERIFY_RTOL * np.abs(expected)):
        raise ExportError(
            f"the exported model disagrees with the torch policy (max |Δaction| = {float(err.max()):.3g} on "
            f"{VERIFY_BATCH} observations): the actor or its normaliser computes something the exporter does not "
            "translate"
        )


# -- the reference motion ------------------------------------------------------------------------------------------


def _sha256_bytes(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def write_motion_for_policy(
    clip: MotionClip,
    folder: str | os.PathLike[str],
    motion_id: str,
    anchor_body: str,
    *,
    overwrite: bool = False,
) -> tuple[Path, MotionRef]:
    """Write ``clip`` as ``folder/<motion_id>.npz`` for deploy and return ``(path, MotionRef)``.

    The file is ``contract.motion.save_motion``'s layout (deterministic bytes, atomic write). It holds the keys
    deploy's ``load_motion`` reads — ``joint_names``, ``fps`` (shape (1,)), ``joint_pos``, ``joint_vel`` and, when
    ``anchor_body`` is given, ``anchor_pos_w`` / ``anchor_quat_w`` (exact copies of that body's ``body_pos_w`` /
    ``body_quat_w``) — plus the rest of the clip, which deploy ignores. ``anchor_body=""``: no anchor arrays.

    Two different hashes, on purpose:

    - ``MotionClip.sha256`` (also stored in the file under the key ``"sha256"``) is a CONTENT hash: fps, names and
      every array as float64, ``source`` excluded; it identifies the motion whatever file holds it.
    - ``MotionRef.sha256``, returned here, is the SHA-256 of the FILE's bytes, which is what deploy's
      ``load_motion`` checks (``sha256_file(path) == MotionRef.sha256``). It also covers ``source``, the anchor
      copies and the format version. Rewriting the same clip with the same source and anchor gives the same bytes,
      hence the same MotionRef.

    Raises ExportError when ``motion_id`` is not a plain file stem, the clip has no body ``anchor_body``, or
    ``<motion_id>.npz`` already exists with other bytes (a policy exported earlier may name it; pass
    ``overwrite=True`` to replace it).
    """
    if not isinstance(clip, MotionClip):
        raise ExportError(f"clip must be a MotionClip, got {type(clip).__name__}")
    if (
        not isinstance(motion_id, str)
        or not motion_id
        or motion_id.startswith(".")
        or any(c in motion_id for c in "/\\\0")
    ):
        raise ExportError(f"motion_id must be a plain file stem such as 'walk_01' (no folders), got {motion_id!r}")
    if anchor_body and anchor_body not in clip.body_names:
        raise ExportError(
            f"anchor body {anchor_body!r} is not in the clip (bodies: {list(clip.body_names)}); fill the body poses "
            "with forward kinematics first, or pass anchor_body='' for a policy without anchor terms"
        )
    path = Path(folder) / f"{motion_id}.npz"
    previous = _sha256_bytes(path) if path.is_file() else None
    tmp_dir = path.parent
    tmp_dir.mkdir(parents=True, exist_ok=True)
    # Written under a temp name first, so an existing file with other content is compared before being replaced.
    staged = tmp_dir / f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.staged.npz"
    try:
        save_motion(clip, staged, anchor_body=anchor_body or None)
        digest = _sha256_bytes(staged)
        if previous is not None and previous != digest and not overwrite:
            raise ExportError(
                f"{path} already exists with other content (sha256 {previous}, the new clip gives {digest}); a "
                "policy exported earlier may name it: pick another motion_id or pass overwrite=True"
            )
        os.replace(staged, path)
    finally:
        staged.unlink(missing_ok=True)
    ref = MotionRef(
        id=motion_id,
        sha256=digest,
        fps=clip.fps,
        num_frames=clip.num_frames,
        anchor_body=anchor_body,
        source=clip.source,
    )
    return path, ref
