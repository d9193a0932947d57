import os

import numpy as np
import pytest
import torch
from hypothesis import settings

from snnmap.models import build_model, scale_to_spike

# Property tests: CI runs the "ci" profile, derandomized (the same examples every run, so it
# cannot fail at random); `HYPOTHESIS_PROFILE=deep pytest --hypothesis-seed=N` runs every
# property test on 1,000 random examples (HYPOTHESIS_DEEP_EXAMPLES to change), before a release.
PROFILE = os.environ.get("HYPOTHESIS_PROFILE", "ci")
settings.register_profile("ci", derandomize=True, database=None, print_blob=True)
settings.register_profile("deep", database=None, print_blob=True)
settings.load_profile(PROFILE)


def examples(ci: int) -> int:
    """A property test's example count: ``ci`` under the CI profile, the deep count under "deep"."""
    return int(os.environ.get("HYPOTHESIS_DEEP_EXAMPLES", 1000)) if PROFILE == "deep" else ci


def assert_bit_exact(program, qgraph, inputs):
    """The event simulator and the integer reference agree on every spike, membrane, readout and current."""
    from snnmap.reference import run_reference
    from snnmap.sim import simulate

    trace, ref = simulate(program, inputs), run_reference(qgraph, inputs)
    for name in ref.spikes:
        np.testing.assert_array_equal(trace.spikes[name], ref.spikes[name], err_msg=f"spikes of {name}")
        np.testing.assert_array_equal(trace.membrane[name], ref.membrane[name], err_msg=f"membrane of {name}")
    assert set(trace.readout) == set(ref.readout) and set(trace.current) == set(ref.current)
    for name in ref.readout:
        np.testing.assert_array_equal(trace.readout[name], ref.readout[name], err_msg=f"readout of {name}")
    for name in ref.current:
        np.testing.assert_array_equal(trace.current[name], ref.current[name], err_msg=f"synaptic current of {name}")
    return trace, ref


def lidar_like(frames: int, batch: int, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """LIDAR spike images and kinematics from the generator in snnmap.data."""
    from snnmap.data import sample_inputs

    lidar, kinematics = sample_inputs(frames, batch, seed)
    return torch.as_tensor(lidar), torch.as_tensor(kinematics)


@pytest.fixture(scope="session")
def lidar_batch() -> tuple[torch.Tensor, torch.Tensor]:
    return lidar_like(24, 4, seed=0)


def spiking_snn(alpha: float = 0.6, gain: str = "1", seed: int = 0, inputs=None):
    """A seeded LidarSNN rescaled so that every LIF layer fires on ``inputs``."""
    model = build_model("lidar-snn", alpha=alpha, gain=gain, seed=seed)
    if not (gain == "1-alpha" and alpha == 1.0):
        scale_to_spike(model, *(inputs if inputs is not None else lidar_like(24, 4, seed)))
    return model.eval()


@pytest.fixture
def one_torch_thread():
    """Tiny tensors on a shared 2-core machine: one thread avoids OpenMP stalls."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(0)


@pytest.fixture(scope="session")
def paper_compiled(lidar_batch):
    """The paper's full LidarSNN (seeded, rescaled to spike) compiled for generic-core."""
    from snnmap.compilers.pipeline import compile_graph
    from snnmap.frontends import from_torch
    from snnmap.hw_models import load_target

    model = spiking_snn(alpha=0.6, gain="1-alpha", seed=3, inputs=lidar_batch)
    calibration = {"lidar": lidar_batch[0].numpy(), "kinematics": lidar_batch[1].numpy()}
    return compile_graph(from_torch(model), load_target("generic-core"), calibration), model


@pytest.fixture(scope="session")
def paper_frames():
    lidar, kinematics = lidar_like(40, 1, seed=11)
    return {"lidar": lidar.numpy(), "kinematics": kinematics.numpy()}
