"""Sensor and actuator models do what they claim."""

import numpy as np
import pytest

from fsw.errors import ConfigError
from sim.environment.actuators import ActuatorModel
from sim.engine.run import run_scenario
from config.scenario import load_scenario
from sim.environment.sensors import SensorModel


def test_noise_and_bias_statistics_with_a_fixed_seed():
    sensor = SensorModel(2, noise_std=[0.1, 0.02], bias=[0.5, -0.25], seed=7)
    samples = np.array([sensor.measure(i, np.zeros(2)).x for i in range(20000)])
    se = np.array([0.1, 0.02]) / np.sqrt(len(samples))
    assert np.all(np.abs(samples.mean(axis=0) - [0.5, -0.25]) < 4 * se)
    assert np.allclose(samples.std(axis=0), [0.1, 0.02], rtol=0.03)
    again = SensorModel(2, noise_std=[0.1, 0.02], bias=[0.5, -0.25], seed=7)
    assert np.array_equal(again.measure(0, np.zeros(2)).x, samples[0])


def test_delay_delivers_the_state_of_k_cycles_ago():
    sensor = SensorModel(1, delay_cycles=3)
    frames = [sensor.measure(i * 10, np.array([float(i)])) for i in range(8)]
    assert [f.valid for f in frames] == [False] * 3 + [True] * 5
    assert [f.x[0] for f in frames[3:]] == [0.0, 1.0, 2.0, 3.0, 4.0]
    assert frames[5].t_ns == 50


def test_a_pure_sensor_remakes_its_frames_values_to_the_bit():
    """A sensor without delay, noise or dropout (``pure``) makes each frame of its measurement
    alone, and ``values_of`` remakes a run's frames' values from its measurements in one sum:
    the same bits (signed zeros, NaN and infinities included); any of the three makes it not
    pure."""
    rng = np.random.default_rng(3)
    xs = rng.normal(size=(50, 3)) * 10.0 ** rng.integers(-300, 300, size=(50, 3))
    xs[0] = [-0.0, 0.0, np.nan]
    xs[1] = [np.inf, -np.inf, -0.0]
    for bias in (0.0, [0.5, -0.0, 1e-300]):
        sensor = SensorModel(3, bias=bias)
        assert sensor.pure
        frames = [sensor.measure(i, x, 2.5) for i, x in enumerate(xs)]
        assert all(f.valid and f.schedule == 2.5 for f in frames)
        made = np.array([f.x for f in frames])
        assert made.tobytes() == sensor.values_of(xs).tobytes()
    for impure in ({"noise_std": 0.1}, {"delay_cycles": 1}, {"dropout": 0.1}):
        assert not SensorModel(3, **impure).pure


def test_dropout_rate():
    sensor = SensorModel(1, dropout=0.2, seed=1)
    valid = np.array([sensor.measure(i, np.zeros(1)).valid for i in range(20000)])
    assert abs((~valid).mean() - 0.2) < 4 * np.sqrt(0.2 * 0.8 / valid.size)


def test_saturation_and_rate_limit():
    act = ActuatorModel(2, saturation=[1.0, 2.0], rate_limit=[10.0, 1e9])
    dt_ns = 10_000_000                        # 10 ms: at most 0.1 change per cycle on u1
    first = act.apply(np.array([5.0, -5.0]), dt_ns)
    assert np.array_equal(first, [1.0, -2.0])  # saturated, no rate limit on the first command
    second = act.apply(np.array([-5.0, 5.0]), dt_ns)
    assert np.allclose(second, [0.9, 2.0])
    for _ in range(50):
        u = act.apply(np.array([-5.0, 5.0]), dt_ns)
        assert np.all(np.abs(u) <= [1.0, 2.0])
    assert np.allclose(u, [-1.0, 2.0])


@pytest.mark.parametrize("build, key", [
    (lambda: SensorModel(2, noise_std=[0.1]), "noise_std"),
    (lambda: SensorModel(2, delay_cycles=-1), "delay_cycles"),
    (lambda: SensorModel(2, dropout=1.5), "dropout"),
    (lambda: SensorModel.from_config(2, {"jitter": 1}), "unknown entries"),
    (lambda: ActuatorModel(1, saturation=0.0), "saturation"),
    (lambda: ActuatorModel.from_config(1, {"deadband": 1}), "unknown entries"),
])
def test_bad_models_are_named(build, key):
    with pytest.raises(ConfigError, match=key):
        build()


def test_harness_runs_with_models_and_is_repeatable(tmp_path):
    over = {"tf": 1.0, "sensor": {"noise_std": 0.01, "delay_cycles": 2, "seed": 3},
            "actuator": {"saturation": 0.5}}
    a = run_scenario(load_scenario("benchmark2d", over), tmp_path / "a.npz")
    b = run_scenario(load_scenario("benchmark2d", over), tmp_path / "b.npz")
    ideal = run_scenario(load_scenario("benchmark2d", {"tf": 1.0}), tmp_path / "c.npz")
    assert np.array_equal(a.u, b.u) and np.array_equal(a.x, b.x)
    assert np.max(np.abs(a.u_applied)) <= 0.5
    assert a.events[:2] == ["mode_command", "mode_command"]      # boot: no valid frame yet
    assert not np.array_equal(a.x, ideal.x)
