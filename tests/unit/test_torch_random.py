"""vadcli.torch_random draws torch's CPU random numbers bit for bit without torch.

The planner's restart perturbations and the untrained network come from it on every torch-free path, so
a single differing bit would change results; these tests hold it to torch itself over many seeds and
every size the code draws (and odd ones around the 16-element block of torch's normal_fill).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from robots.toy import ToyRobot
from robots.vacuumbot import VacuumBot
from vadcli.model.records import default_architecture, untrained_model
from vadcli.model.style_net import StyleNet
from vadcli.seeding import child_seed
from vadcli.torch_random import TorchGenerator, linear_init

SEEDS = [0, 1, 2, 3, 17, 5489, 2**31 - 1, 2**32 - 1, 2**32, 2**32 + 5, 2**40 + 7, 2**63 - 1, 2**64 - 1]
SIZES = [*range(1, 41), 47, 64, 99, 100, 165, 1000]


def torch_randn(seed: int, shape: tuple[int, ...]) -> np.ndarray:
    generator = torch.Generator().manual_seed(seed)
    return torch.randn(shape, generator=generator, dtype=torch.float64).numpy()


@pytest.mark.parametrize("seed", SEEDS)
def test_randn_is_torch_randn_for_every_size(seed: int) -> None:
    for size in SIZES:
        ours = TorchGenerator(seed).randn((size,))
        assert ours.dtype == np.float64
        assert np.array_equal(ours, torch_randn(seed, (size,))), size


def test_randn_is_torch_randn_for_the_planners_perturbations() -> None:
    # diversify draws (horizon, controls) under a seed from a SHA-256 digest, up to 2**63.
    rng = np.random.default_rng(0)
    seeds = [int(s) for s in rng.integers(0, 2**63, size=20, dtype=np.int64)]
    robot = VacuumBot()
    horizons = sorted({robot.horizon(robot.sample_task(np.random.default_rng(i))) for i in range(40)})
    shapes = [(h, 3) for h in horizons] + [(10, 1), (11, 3), (5, 3), (2, 3)]
    for seed in seeds:
        for shape in shapes:
            assert np.array_equal(TorchGenerator(seed).randn(shape), torch_randn(seed, shape)), (seed, shape)


def test_one_generator_gives_torchs_sequence_of_draws() -> None:
    # Small tensors keep the second Box-Muller sample in the generator for the next draw.
    for seed in range(30):
        theirs = torch.Generator().manual_seed(seed)
        ours = TorchGenerator(seed)
        for shape in [(3,), (1,), (17,), (5,), (16,), (1,), (33,), (2,)]:
            expected = torch.randn(shape, generator=theirs, dtype=torch.float64).numpy()
            assert np.array_equal(ours.randn(shape), expected), (seed, shape)
        expected = torch.empty(7, dtype=torch.float64).uniform_(-0.3, 0.3, generator=theirs).numpy()
        assert np.array_equal(ours.uniform_((7,), -0.3, 0.3), expected)


def test_manual_seed_starts_over() -> None:
    ours = TorchGenerator(4)
    first = ours.randn((5,))
    ours.randn((3,))
    assert np.array_equal(ours.manual_seed(4).randn((5,)), first)


@pytest.mark.parametrize("shape", [(8, 8), (16, 16), (3, 16), (4, 4), (8, 8), (1,), (1000,)])
def test_uniform_is_torch_uniform(shape: tuple[int, ...]) -> None:
    for seed in range(25):
        low, high = -0.35355339059327373 * (seed % 3 + 1), 0.35355339059327373 * (seed % 3 + 1)
        expected = torch.empty(shape, dtype=torch.float64)
        expected.uniform_(low, high, generator=torch.Generator().manual_seed(seed))
        ours = TorchGenerator(seed).uniform_(shape, low, high)
        assert ours.shape == shape
        assert np.array_equal(ours, expected.numpy())


def test_linear_init_is_nn_linear_under_manual_seed() -> None:
    layers = [(8, 8), (16, 16), (16, 3), (4, 4), (8, 8), (3, 1)]
    for seed in range(40):
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            modules = [torch.nn.Linear(i, o, dtype=torch.float64) for i, o in layers]
        generator = TorchGenerator(seed)
        for module, (inputs, outputs) in zip(modules, layers, strict=True):
            weight, bias = linear_init(generator, inputs, outputs)
            assert np.array_equal(weight, module.weight.detach().numpy()), (seed, inputs, outputs)
            assert np.array_equal(bias, module.bias.detach().numpy()), (seed, inputs, outputs)


@pytest.mark.parametrize("robot", [VacuumBot(), ToyRobot()], ids=["vacuumbot", "toy"])
def test_untrained_model_is_torchs_default_init_bit_for_bit(robot: VacuumBot | ToyRobot) -> None:
    for seed in [0, 1, 2, 7, 123, 2**31]:
        model = untrained_model(robot, seed)  # type: ignore[arg-type]
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(child_seed(seed, "untrained-network"))
            net = StyleNet(default_architecture(robot))  # type: ignore[arg-type]
        expected = net.weights()
        ours = model.networks["vad"]
        assert list(ours) == list(expected)
        for name, value in expected.items():
            assert ours[name].dtype == np.float64 and ours[name].shape == value.shape
            assert np.array_equal(ours[name], value), (seed, name)


def test_seeds_outside_the_generators_range_are_refused() -> None:
    with pytest.raises(ValueError, match="seed"):
        TorchGenerator(-1)
    with pytest.raises(ValueError, match="seed"):
        TorchGenerator(2**64)
