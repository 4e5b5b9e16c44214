"""The ``real_scarab`` preset: its new effects do what they say; its lidar is the real log's."""

from dataclasses import fields
import math

from macn_nav.scan import ScanSpec, TOO_CLOSE
import numpy as np
import pytest
from sim_bridge.env import ScarabNavEnv
from sim_bridge.geometry import SimError
from sim_bridge.lidar import normalise_ranges
from sim_bridge.lidar_errors import load_scans, measure
from sim_bridge.randomization import FAILED_ECHO, get_randomization, PRESETS, Randomization

SPEC = ScanSpec()
REAL = PRESETS['real_scarab']
NEW_FIELDS = ('scan_noise_per_metre', 'too_close', 'far_too_close', 'far_range',
              'angular_deadband', 'angular_limit')
STRAIGHT, HALF_LEFT, HARD_LEFT = 2, 3, 4


def _poses(randomization, actions, seed=0):
    env = ScarabNavEnv('lab', randomization=randomization)
    _, info = env.reset(seed=seed)
    poses = [info['pose']]
    for action in actions:
        poses.append(env.step(action)[4]['pose'])
    env.close()
    return np.array(poses)


def test_the_new_fields_change_nothing_by_default_and_the_old_presets_leave_them_so():
    default = Randomization()
    for name in ('nominal', 'reality_gap', 'domain_randomization'):
        preset = PRESETS[name]
        assert all(getattr(preset, field) == getattr(default, field) for field in NEW_FIELDS)
    assert default.far_range == default.angular_limit == math.inf
    rates = np.linspace(-1.0, 1.0, 9)
    assert default.turn(rates) is rates
    ranges = np.array([0.5, np.inf, -np.inf, 3.0])
    assert default.corrupt(ranges, np.random.default_rng(0), SPEC) is ranges
    assert not default.corrupts_scans and REAL.corrupts_scans


def test_real_scarab_draws_lie_within_its_documented_ranges():
    rng = np.random.default_rng(0)
    draws = [REAL.sample(rng) for _ in range(400)]
    # 1-2 steps of 0.1 s: 100-200 ms of command latency, both drawn; no gain, bias or scan delay.
    assert {draw.command_latency for draw in draws} == {1, 2}
    assert {draw[:4] for draw in draws} == {(1.0, 1.0, 0.0, 0.0)}
    assert {draw.scan_latency for draw in draws} == {0}
    slips = [REAL.slip_factor(rng) for _ in range(1000)]
    assert 0.9 <= min(slips) < 0.91 and 0.99 < max(slips) <= 1.0


def test_the_dead_zone_shrinks_turn_rates_and_the_limit_caps_them():
    turn = Randomization(angular_deadband=0.1, angular_limit=0.8).turn
    np.testing.assert_allclose(turn(np.array([-1.0, -0.5, -0.1, -0.05, 0.0, 0.05, 0.5, 1.0])),
                               [-0.8, -0.4, 0.0, 0.0, 0.0, 0.0, 0.4, 0.8])
    # In the simulator: a half turn inside a wide dead zone drives straight on ...
    straight = _poses('nominal', [STRAIGHT] * 5)
    np.testing.assert_allclose(_poses(Randomization(angular_deadband=0.6), [HALF_LEFT] * 5),
                               straight, atol=1e-12)
    # ... and a hard turn limited to 0.5 rad/s is the half turn.
    np.testing.assert_allclose(_poses(Randomization(angular_limit=0.5), [HARD_LEFT] * 5),
                               _poses('nominal', [HALF_LEFT] * 5), atol=1e-12)


def test_real_scarab_commands_take_effect_one_or_two_steps_late():
    for seed in range(4):
        poses = _poses('real_scarab', [HARD_LEFT] * 4, seed)
        np.testing.assert_array_equal(poses[1], poses[0])  # the first step: still standing
        assert poses[3][2] != poses[0][2]  # turning by the third


def test_failed_echoes_read_zero_by_the_true_range_and_the_policy_sees_too_close():
    ranges = np.array([0.5, 1.0, 2.9, 3.0, 4.0, np.inf])
    rng = np.random.default_rng(0)
    far = Randomization(far_too_close=1.0, far_range=3.0).corrupt(ranges, rng, SPEC)
    np.testing.assert_array_equal(far, [0.5, 1.0, 2.9, FAILED_ECHO, FAILED_ECHO, FAILED_ECHO])
    near = Randomization(too_close=1.0, far_range=3.0).corrupt(ranges, rng, SPEC)
    np.testing.assert_array_equal(near[:3], FAILED_ECHO)
    np.testing.assert_array_equal(near[3:], ranges[3:])
    assert (normalise_ranges(far, SPEC)[3:] == TOO_CLOSE).all()
    many = Randomization(too_close=0.3).corrupt(np.full(20000, 2.0), rng, SPEC)
    assert (many == FAILED_ECHO).mean() == pytest.approx(0.3, abs=0.01)


def test_range_noise_grows_with_range_by_its_own_field():
    noisy = Randomization(scan_noise=0.01, scan_noise_per_metre=0.02)
    rng = np.random.default_rng(0)
    for distance in (1.0, 4.0):
        errors = noisy.corrupt(np.full(20000, distance), rng, SPEC) - distance
        assert errors.std() == pytest.approx(0.01 + 0.02 * distance, rel=0.03)


@pytest.mark.parametrize('bad', [
    {'angular_limit': 0.0}, {'far_range': -1.0}, {'too_close': 1.5}, {'far_too_close': -0.1},
    {'angular_deadband': math.inf}, {'scan_noise_per_metre': math.nan}])
def test_out_of_range_effects_are_refused(bad):
    with pytest.raises(SimError):
        get_randomization(bad)


def test_every_field_has_a_docstring_line_in_the_class_source():
    import inspect
    source = inspect.getsource(Randomization)
    for field in fields(Randomization):
        head = source.split(f'    {field.name}:')[1]
        assert head.split('\n')[1].strip().startswith('"""'), field.name


def test_the_presets_lidar_is_the_hokuyo_logs(shared_dir):
    errors = measure(*load_scans(shared_dir / 'data/real_scans/ccny_hokuyo_demo/scans.npz'))
    # The log: 681 beams over 239 degrees, which the adapter resamples to the model's 100 bins.
    assert (errors.scans, errors.beams) == (360, 681)
    assert errors.fov_degrees == pytest.approx(239.06, abs=0.01)
    assert errors.too_close_share == pytest.approx(13342 / (360 * 681))
    assert errors.model_too_close_share > errors.too_close_share  # ~7 beams per bin, nearest
    assert errors.no_return_share == REAL.dropout == 0.0
    assert REAL.far_range == errors.far_range
    assert REAL.too_close == round(errors.near_too_close, 3)
    assert REAL.far_too_close == round(errors.far_too_close, 2)
    assert REAL.scan_noise == round(errors.noise, 3)
    assert abs(errors.noise_per_metre) < 0.001 and REAL.scan_noise_per_metre == 0.0
