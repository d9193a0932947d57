"""A trained sweep run on a chip: compile, verify on the test fold, on-chip accuracy and cost.

:func:`deploy_snn` compiles a trained SNN's model file onto a target, calibrated on the run's
*training* sequences only (each cut to ``calibration_frames`` or the shortest, one per batch
entry), writes the compiled folder (``snnmap compile``'s layout; its ``report.json`` is the
cost report on the test sequences cut to the same length, batched), then verifies the event
simulator against the PyTorch integer reference on every frame of every *test* sequence,
each from zero state (:func:`snnmap.verify_dataset.check_sequences`). The simulator's output
spikes are the chip's motor commands (2s - 1); their MSE against the labels, pooled over all
test frames and both channels as the float test MSE is, is ``onchip_mse``, next to the
sign-error rate, pooled and per channel (``onchip_error_rate``, ``_right``, ``_left``). The per-frame
cost figures sum each test sequence's cost-report totals and divide by the test frames
(latency: the frame-weighted mean of the mean timestep latency).

:func:`deploy_cnn` gives the CNN twin's energy per frame under the cost report's
compute-only (``MACs x mac_pj``) and memory-inclusive (plus one 32-bit weight read per MAC,
Horowitz's 20 pJ per 64-bit read scaled) models with the target's figures; a CNN does not
run on a spiking chip, so it has no on-chip MSE.

A target that cannot take the model (a one-line :class:`~snnmap.errors.SnnmapError` from the
compiler, such as xylo-audio2 refusing a convolution) is a :class:`Deployment` with status
``refused`` and that line as its ``reason``, never an exception.
"""

from __future__ import annotations

import math
import re
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from snnmap.errors import SnnmapError
from snnmap.training.data import Series, TrainingData
from snnmap.training.train import sign_errors

STATUSES = ("ok", "mismatch", "refused", "cnn", "pending")
ENERGY_TERMS = ("sops", "updates_active", "updates_inactive", "packets", "hops_ew", "hops_ns", "dense_macs", "static")
TARGET_COLUMNS = (
    "target", "status", "reason", "bit_exact", "verified_frames", "verified_sequences", "onchip_mse", "onchip_error_rate",
    "onchip_spurious_rate", "onchip_missed_rate", "onchip_error_rate_right", "onchip_error_rate_left", "sops_per_frame", "sops_weights_per_frame", "macs_per_frame",
    "energy_per_frame_pj", *(f"energy_{t}_per_frame_pj" for t in ENERGY_TERMS), "compute_only_pj_per_frame",
    "memory_inclusive_pj_per_frame", "latency_us", "latency_cycles", "cores", "chips", "neurons", "synapses", "memory_bits",
    "compiled_dir",
)


@dataclass(frozen=True)
class Deployment:
    """One (run, target) result: the :data:`TARGET_COLUMNS` of its ``runs.csv`` row. Figures
    are per frame (one frame = one timestep = one inference); NaN where they do not apply."""

    target: str
    status: str
    reason: str = ""
    bit_exact: float = math.nan  # 1.0 / 0.0 (NaN: not verified); a float so that a CSV column of them reads back numeric
    verified_frames: float = math.nan
    verified_sequences: float = math.nan
    onchip_mse: float = math.nan
    onchip_error_rate: float = math.nan
    onchip_spurious_rate: float = math.nan
    onchip_missed_rate: float = math.nan
    onchip_error_rate_right: float = math.nan
    onchip_error_rate_left: float = math.nan
    sops_per_frame: float = math.nan
    sops_weights_per_frame: float = math.nan
    macs_per_frame: float = math.nan
    energy_per_frame_pj: float = math.nan
    energy_sops_per_frame_pj: float = math.nan
    energy_updates_active_per_frame_pj: float = math.nan
    energy_updates_inactive_per_frame_pj: float = math.nan
    energy_packets_per_frame_pj: float = math.nan
    energy_hops_ew_per_frame_pj: float = math.nan
    energy_hops_ns_per_frame_pj: float = math.nan
    energy_dense_macs_per_frame_pj: float = math.nan
    energy_static_per_frame_pj: float = math.nan
    compute_only_pj_per_frame: float = math.nan
    memory_inclusive_pj_per_frame: float = math.nan
    latency_us: float = math.nan
    latency_cycles: float = math.nan
    cores: float = math.nan
    chips: float = math.nan
    neurons: float = math.nan
    synapses: float = math.nan
    memory_bits: float = math.nan
    compiled_dir: str = ""

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise ValueError(f"status must be one of {STATUSES}, not {self.status!r}")

    def row(self) -> dict:
        """The columns of the ``runs.csv`` row, in :data:`TARGET_COLUMNS` order."""
        return asdict(self)


def target_dirname(target: str) -> str:
    """A folder name for a target given by name or ``.toml`` path (its stem, file-name safe)."""
    return re.sub(r"[^A-Za-z0-9._-]+", "_", Path(target).stem) or "target"


def cut_batch(series: list[Series], frames: int) -> dict[str, np.ndarray]:
    """Network inputs from sequences cut to one length (``frames`` or the shortest), one per batch entry."""
    length = min(frames, min(s.frames for s in series))
    lidar = np.stack([s.spikes[:length, None].astype(np.float32) for s in series], axis=1)
    kinematics = np.stack([s.states[:length].astype(np.float32) for s in series], axis=1)
    return {"lidar": lidar, "kinematics": kinematics}


def deploy_cnn(target: str, macs_per_frame: float) -> Deployment:
    """The CNN's MAC energy per frame under the compute-only and memory-inclusive models with ``target``'s figures."""
    from snnmap.hw_models import load_target
    from snnmap.reports.cost import CNN_WEIGHT_BITS, SRAM_READ_BITS, SRAM_READ_PJ

    energy = load_target(target).energy
    read = SRAM_READ_PJ * CNN_WEIGHT_BITS / SRAM_READ_BITS
    return Deployment(target, "cnn", "a CNN does not run on a spiking chip: MAC energy under the compute-only and memory-inclusive models",
                      macs_per_frame=macs_per_frame, compute_only_pj_per_frame=macs_per_frame * energy.mac_pj,
                      memory_inclusive_pj_per_frame=macs_per_frame * (energy.mac_pj + read))


def deploy_snn(model_file: str | Path, data: TrainingData, train_names: list[str], test_names: list[str], target: str,
               outdir: str | Path, *, calibration_frames: int = 32, seed: int = 0, compiled_dir: str = "") -> Deployment:
    """Compile ``model_file`` onto ``target`` into ``outdir`` and verify it on ``test_names`` (see the module doc).
    ``compiled_dir`` is how the row names ``outdir`` (relative to the results folder)."""
    from snnmap.frontends import load_graph
    from snnmap.outputs import compile_to_dir
    from snnmap.verify_dataset import check_sequences

    if data.root is None:
        raise SnnmapError("deploying a run needs the dataset folder on disk; load the data with load_training_data(DIR)")
    graph = load_graph(model_file)
    calibration = cut_batch(data.select(train_names), calibration_frames)
    evaluation = cut_batch(data.select(test_names), calibration_frames)
    try:
        compile_to_dir(graph, target, calibration, evaluation, outdir, seed=seed, progress=False)
    except SnnmapError as exc:
        return Deployment(target, "refused", " ".join(str(exc).split()))
    verdict, checks = check_sequences(outdir, data.root, test_names, workers=1, progress=False)
    labels = {s.name: s.commands.astype(np.float64) for s in data.select(test_names)}
    squared, spurious, missed = 0.0, np.zeros(2), np.zeros(2)
    for check in checks:
        (spikes,) = check.outputs.values()  # the paper's network has one output: two motor neurons
        command = np.where(spikes.reshape(len(spikes), -1) > 0, 1.0, -1.0)
        label = labels[check.name]
        squared += float(((command - label) ** 2).sum())
        wrong = sign_errors(command, label)
        spurious, missed = spurious + wrong[0], missed + wrong[1]
    frames = sum(c.frames for c in checks)
    cells, channels = 2 * frames, (spurious + missed) / frames
    total = lambda key: sum(float(c.totals[key] or 0.0) for c in checks)  # noqa: E731
    first = checks[0].totals
    reason = "" if verdict.exact else " ".join(verdict.line().split("\n")[-1].split())
    return Deployment(
        target, "ok" if verdict.exact else "mismatch", reason, float(verdict.exact), frames, len(checks),
        squared / cells, float((spurious + missed).sum()) / cells, float(spurious.sum()) / cells, float(missed.sum()) / cells,
        float(channels[0]), float(channels[1]),
        total("sops") / frames, total("sops_weights") / frames, float(first["macs_per_step"]), total("energy_pj") / frames,
        *(total(f"energy_{t}_pj") / frames for t in ENERGY_TERMS),
        total("snn_compute_pj") / frames, total("snn_memory_pj") / frames,
        sum(float(c.totals["latency_us"]) * c.frames for c in checks) / frames,
        sum(float(c.totals["latency_cycles"]) * c.frames for c in checks) / frames,
        float(first["cores"]), float(first["chips"]), float(first["neurons"]), float(first["synapses"]), float(first["memory_bits"]),
        compiled_dir,
    )
