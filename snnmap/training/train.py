r"""One training run: BPTT over sequence windows, then evaluation on whole test sequences.

Training (paper Sec. III-C, IV): each epoch tiles the training sequences into windows of
``window`` frames (:func:`~snnmap.training.data.windows`), shuffles them and takes Adam
steps (lr ``1e-3``, default betas) on batches of ``batch`` windows. The SNN runs each
window from zero membrane state (BPTT through all its steps); the CNN is stateless and
sees the same frames. The loss is the mean squared error over frames, batch and both
motor channels,

.. math:: L = \frac{1}{W B \cdot 2} \sum_{k, b, j} \bigl(y_{kbj} - c_{kbj}\bigr)^2,
   \qquad y \in \{-1, +1\},

where for the CNN :math:`c` is its raw (linear) output, clipped to [-1, 1] only in its
command, and for the SNN it depends on ``loss``:

* ``"spikes"`` (the paper's recipe): :math:`c = 2s - 1`, the remapped output spike, with
  the surrogate gradient through :math:`s`;
* ``"membrane"`` (default): :math:`c = \tanh(V - \theta)`, with :math:`V` the output
  neurons' membrane before reset. Its sign is the spike's (``V >= theta`` fires), so the
  deployed network and the test metric are unchanged. Why: labels are ~90 % "+1" per
  channel, and on frames it cannot yet tell apart the spike loss is lowest when the
  output always fires. Its membrane then climbs far above threshold, where the Gaussian
  surrogate is ~0, and the network stops learning (measured: it stays at the
  always-forward MSE for 20 epochs). The tanh keeps a gradient that grows with the
  error while the membrane is near threshold.

Kinematics are standardised with mean and std of the training frames; after training the
map is folded into FC2 (:meth:`~snnmap.training.data.Standardizer.fold_into`), so the
saved model takes raw kinematics like every other snnmap consumer, and the statistics go
into the metadata.

Initialisation: PyTorch's default init leaves the LIF layers below threshold (with gain
1 - alpha even more so), the surrogate gradient vanishes through the depth and the output
never learns to fire. So the SNN's weights are first rescaled per layer to fire at
``init_rate`` (default 0.1) on a few training windows
(:func:`~snnmap.models.scale_to_spike`, a data-dependent init in the spirit of LSUV), and
then one shift of the output layer's bias makes the outputs fire, on average, as often as
their labels are +1 on those windows (the label prior, as a classifier's bias is set to
the class prior).

Evaluation runs the network over each whole test sequence from zero state (all test
sequences at once, zero-padded at the end and masked, which leaves a causal network's
outputs unchanged) and reports the MSE pooled over all test frames and both channels
next to the sign-error rate: the fraction of channel-frames whose output has the wrong
sign (CNN: output <= 0 counts as -1), pooled and per channel (right, left). For the SNN
every error is a wrong spike, so MSE = 4 x error rate, while the CNN's output can
hedge (MSE below 4 x its error rate); errors split into *spurious* spikes (spike where
the label is -1) and *missed* spikes (none where it is +1). ``baseline_mse`` is the MSE of
always driving forward, (+1, +1), on the same frames: a model below it has learnt
something beyond the commands' ~90 % prior.

Determinism: the weights come from ``build_model(seed=seed)`` and the window order from
``numpy.random.SeedSequence([seed, fold])``; on CPU with a fixed thread count two runs
with the same arguments give identical weights and metrics.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field

import numpy as np
import torch
from torch import Tensor, nn

from snnmap.errors import SnnmapError
from snnmap.models import LidarConfig, LidarSNN, build_model, scale_to_spike
from snnmap.nn import GAINS, reset_state, run_sequence
from snnmap.training.data import (
    Series,
    Standardizer,
    TrainingData,
    batch_tensors,
    train_test_names,
    windows,
)
from snnmap.training.ops import OpCounter

MODEL_KINDS = ("lidar-snn", "lidar-cnn")
SNN_LOSSES = ("membrane", "spikes")
_INIT_WINDOWS = 4


@dataclass(frozen=True)
class TrainSettings:
    """Optimisation settings shared by every run of a sweep (``device`` excepted)."""

    epochs: int = 90
    window: int = 20
    batch: int = 16
    lr: float = 1e-3
    seed: int = 0
    init_rate: float | None = 0.1
    loss: str = "membrane"
    device: str = "auto"

    def __post_init__(self) -> None:
        for name in ("epochs", "window", "batch"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise SnnmapError(f"{name} must be a positive integer, not {value!r}")
        if self.init_rate is not None and not 0.0 < self.init_rate < 1.0:
            raise SnnmapError(f"init rate must lie in (0, 1), not {self.init_rate!r}")
        if not self.lr > 0:
            raise SnnmapError(f"learning rate must be positive, not {self.lr!r}")
        if self.loss not in SNN_LOSSES:
            raise SnnmapError(f"SNN loss must be {' or '.join(SNN_LOSSES)}, not {self.loss!r}")
        if self.device not in ("auto", "cpu", "cuda"):
            raise SnnmapError(f"device must be auto, cpu or cuda, not {self.device!r}")

    def key(self) -> dict:
        """The settings that change results (everything but the device)."""
        return {k: v for k, v in asdict(self).items() if k != "device"}


@dataclass(frozen=True)
class RunSpec:
    """One cross-validation run: a model (alpha and gain for the SNN) on test fold ``fold``."""

    model: str
    fold: int
    folds: int
    alpha: float | None = None
    gain: str | None = None
    split_seed: int = 0

    def __post_init__(self) -> None:
        if self.model not in MODEL_KINDS:
            raise SnnmapError(f"unknown model {self.model!r}; choose {' or '.join(MODEL_KINDS)}")
        if self.model == "lidar-snn":
            if self.alpha is None or not 0.0 <= self.alpha <= 1.0:
                raise SnnmapError(f"the SNN needs an alpha in [0, 1], not {self.alpha!r}")
            if self.gain not in GAINS:
                raise SnnmapError(f"gain must be one of {', '.join(GAINS)}, not {self.gain!r}")
        elif self.alpha is not None or self.gain is not None:
            raise SnnmapError("alpha and gain apply to lidar-snn only; the CNN has no leak")

    @property
    def run_id(self) -> str:
        """File-name-safe identifier, e.g. ``snn-a0.6-g1-alpha-f0`` or ``cnn-f0``."""
        if self.model == "lidar-cnn":
            return f"cnn-f{self.fold}"
        return f"snn-a{self.alpha:g}-g{self.gain}-f{self.fold}"


@dataclass
class Evaluation:
    """Test metrics of a trained model; ``outputs`` and ``labels`` map sequence names to
    commands ``[T, 2]`` (SNN int8, CNN float32) and label commands (int8)."""

    mse: float
    frames: int
    per_sequence: dict[str, float]
    spurious_rate: float
    missed_rate: float
    ops: dict[str, dict]
    baseline_mse: float
    outputs: dict[str, np.ndarray] = field(repr=False)
    labels: dict[str, np.ndarray] = field(repr=False)
    channel_error_rates: tuple[float, float] = (math.nan, math.nan)

    @property
    def error_rate(self) -> float:
        """Sign errors per channel-frame, both channels pooled (their mean)."""
        return self.spurious_rate + self.missed_rate

    def metrics(self) -> dict:
        keys = ("mse", "frames", "per_sequence", "spurious_rate", "missed_rate", "error_rate", "ops", "baseline_mse")
        right, left = self.channel_error_rates
        return {**{k: getattr(self, k) for k in keys}, "error_rate_right": right, "error_rate_left": left}


def sign_errors(output: np.ndarray, label: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per channel, the counts of spurious (output > 0, label -1) and missed (output <= 0,
    label +1) signs over the frames of ``output`` and ``label`` ``[T, 2]``."""
    positive = output > 0
    return (positive & (label < 0)).sum(axis=0), (~positive & (label > 0)).sum(axis=0)


@dataclass
class RunResult:
    """A finished run: the trained model (CPU, raw-kinematics input), its metadata and test outputs."""

    spec: RunSpec
    model: nn.Module
    metadata: dict
    evaluation: Evaluation


def resolve_device(name: str) -> torch.device:
    """``auto`` is CUDA when available, else CPU; ``cuda`` without a GPU is a user error."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise SnnmapError("--device cuda but torch sees no CUDA GPU; use --device cpu or auto")
    return torch.device(name)


def forward_frames(model: nn.Module, lidar: Tensor, kinematics: Tensor) -> Tensor:
    """Outputs ``[T, B, 2]`` for inputs ``[T, B, ...]``: stepped from zero state for the SNN,
    all frames as one batch for the stateless CNN."""
    if isinstance(model, LidarSNN):
        return run_sequence(model, lidar, kinematics)
    steps, batch = kinematics.shape[:2]
    return model(lidar.flatten(0, 1), kinematics.flatten(0, 1)).unflatten(0, (steps, batch))


def evaluate(model: nn.Module, series: list[Series], device: torch.device | str = "cpu") -> Evaluation:
    """Run ``model`` (raw kinematics) over each whole sequence from zero state; see the module doc."""
    device = torch.device(device)
    lengths = torch.tensor([s.frames for s in series])
    steps, size = int(lengths.max()), series[0].spikes.shape[-1]
    spikes = np.zeros((steps, len(series), 1, size, size), np.uint8)
    states = np.zeros((steps, len(series), 5), np.float32)
    for b, s in enumerate(series):
        spikes[: s.frames, b, 0], states[: s.frames, b] = s.spikes, s.states
    outputs = torch.empty(steps, len(series), 2)
    model.eval()
    reset_state(model)
    with torch.no_grad(), OpCounter(model) as counter:
        for t in range(steps):
            counter.mask = lengths > t
            counter.count_step(int(counter.mask.sum()))
            lidar = torch.from_numpy(spikes[t]).to(device).float()
            outputs[t] = model(lidar, torch.from_numpy(states[t]).to(device)).cpu()
    reset_state(model)
    snn = isinstance(model, LidarSNN)
    commands = model.command(outputs).numpy()
    per_sequence, outs, squared, baseline = {}, {}, 0.0, 0.0
    spurious, missed = np.zeros(2, np.int64), np.zeros(2, np.int64)
    for b, s in enumerate(series):
        command, label = commands[: s.frames, b], s.commands.astype(np.float32)
        error = (command - label) ** 2
        baseline += float(((1.0 - label) ** 2).sum())
        per_sequence[s.name] = float(error.mean())
        squared += float(error.sum())
        wrong = sign_errors(command, label)
        spurious, missed = spurious + wrong[0], missed + wrong[1]
        outs[s.name] = command.astype(np.int8 if snn else np.float32)
    frames = int(lengths.sum())
    cells = 2 * frames
    channels = tuple(float(v) for v in (spurious + missed) / frames)
    return Evaluation(squared / cells, frames, per_sequence, int(spurious.sum()) / cells, int(missed.sum()) / cells,
                      counter.per_frame(dense=not snn), baseline / cells, outs, {s.name: s.commands for s in series}, channels)


def _initialise(model: nn.Module, train: list[Series], scaler: Standardizer, settings: TrainSettings, rng: np.random.Generator, device: torch.device) -> dict[str, float]:
    """Data-dependent SNN initialisation (see the module doc) on a few training windows:
    scale each LIF layer's incoming weights and bias, in forward order, to fire at
    ``settings.init_rate``, then shift the output bias to the label prior.

    Returns the factor per layer plus ``"fc4_bias_shift"`` ({} for the CNN,
    ``init_rate=None`` or a zero input gain).
    """
    if not isinstance(model, LidarSNN) or settings.init_rate is None or (model.gain == "1-alpha" and model.alpha == 1.0):
        return {}
    picks = windows(train, settings.window, rng)[:_INIT_WINDOWS]
    lidar, raw, labels = batch_tensors(train, picks, settings.window, device)
    kinematics = scaler.apply(raw)
    initial = scale_to_spike(model, lidar, kinematics, rate=settings.init_rate)
    initial["fc4_bias_shift"] = _match_output_prior(model, lidar, kinematics, (labels > 0).float().mean((0, 1)))
    return initial


def _match_output_prior(model: LidarSNN, lidar: Tensor, kinematics: Tensor, prior: Tensor) -> float:
    """Add one shift to the output bias, by bisection, so the outputs' mean firing rate
    equals the mean of ``prior`` (per-output rates of +1 labels); returns the shift."""
    bias = model.fc4.bias
    base, target = bias.detach().clone(), float(prior.mean())
    low, high = -32.0, 32.0
    with torch.no_grad():
        for _ in range(24):
            mid = (low + high) / 2
            bias.copy_(base + mid)
            if run_sequence(model, lidar, kinematics).mean().item() < target:
                low = mid
            else:
                high = mid
        bias.copy_(base + high)
    return high


def _loss(model: nn.Module, output: Tensor, membranes: list[Tensor], labels: Tensor, loss: str) -> Tensor:
    """The training loss of the module doc; ``membranes`` are the SNN output's per-step
    pre-reset membranes (empty for the CNN)."""
    if not isinstance(model, LidarSNN):
        return torch.nn.functional.mse_loss(output, labels)  # the CNN's raw output, before its command's clip
    if loss == "membrane":
        return torch.nn.functional.mse_loss(torch.tanh(torch.stack(membranes) - model.fc4_lif.threshold), labels)
    return torch.nn.functional.mse_loss(model.command(output), labels)


def train_run(
    data: TrainingData,
    spec: RunSpec,
    settings: TrainSettings = TrainSettings(),
    config: LidarConfig = LidarConfig(),
    progress: bool = True,
) -> RunResult:
    """Train ``spec`` on all folds but ``spec.fold`` and evaluate it on that fold."""
    from tqdm.auto import tqdm

    from snnmap import __version__

    start = time.perf_counter()
    device = resolve_device(settings.device)
    train_names, test_names = train_test_names(data, spec.fold, spec.folds, spec.split_seed)
    train, test = data.select(train_names), data.select(test_names)
    scaler = Standardizer.fit(train)
    options = {"alpha": spec.alpha, "gain": spec.gain} if spec.model == "lidar-snn" else {}
    model = build_model(spec.model, config, seed=settings.seed, **options).to(device)
    rng = np.random.default_rng(np.random.SeedSequence([settings.seed, spec.fold]))
    initial = _initialise(model, train, scaler, settings, rng, device)
    optimiser = torch.optim.Adam(model.parameters(), lr=settings.lr)
    membranes: list[Tensor] = []
    hook = model.fc4_lif.register_forward_hook(lambda lif, _i, _o: membranes.append(lif.membrane)) if isinstance(model, LidarSNN) else None
    losses: list[float] = []
    bar = tqdm(range(settings.epochs), desc=spec.run_id, unit="epoch", disable=not progress, leave=False)
    for _ in bar:
        model.train()
        picks = windows(train, settings.window, rng)
        total = 0.0
        for i in range(0, len(picks), settings.batch):
            lidar, raw, labels = batch_tensors(train, picks[i : i + settings.batch], settings.window, device)
            membranes.clear()
            output = forward_frames(model, lidar, scaler.apply(raw))
            loss = _loss(model, output, membranes, labels, settings.loss)
            optimiser.zero_grad(set_to_none=True)
            loss.backward()
            optimiser.step()
            total += loss.item() * labels.shape[1]
        losses.append(total / len(picks))
        bar.set_postfix(loss=f"{losses[-1]:.4f}")
    if hook is not None:
        hook.remove()
    reset_state(model)
    scaler.fold_into(model.fc2)
    evaluation = evaluate(model, test, device)
    model = model.cpu()
    metadata = {
        "trained": True,
        "run_id": spec.run_id,
        "model": spec.model,
        "alpha": spec.alpha,
        "gain": spec.gain,
        "fold": spec.fold,
        "folds": spec.folds,
        "split_seed": spec.split_seed,
        "train_sequences": train_names,
        "test_sequences": test_names,
        "data": {"path": data.root, "manifest_sha256": data.checksum},
        "settings": {**settings.key(), "device": str(device)},
        "init_scale": initial,
        "kinematics_standardisation": {**scaler.to_dict(), "folded_into": "fc2"},
        "train_loss": losses,
        "test": evaluation.metrics(),
        "test_mse": evaluation.mse,
        "elapsed_s": time.perf_counter() - start,
        "snnmap_version": __version__,
        "torch_version": str(torch.__version__),
    }
    metadata = json.loads(json.dumps(metadata))
    model.metadata = metadata
    return RunResult(spec, model, metadata, evaluation)
