"""SimulatedHuman: carries its share, pushes when the part lags, pulls when it leads, delayed,
bounded and deterministic for a seed."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from pydrake.common.value import Value
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource, VectorLogSink
from pydrake.trajectories import PiecewisePolynomial

from cowlift_drake.errors import CowliftError
from cowlift_drake.systems import HumanParams, SimulatedHuman
from cowlift_drake.systems.partner.human import HALF_LIP_WEIGHT_N
from tests.systems.helpers import SLOW

# A straight 1 m handle path along +x_W at 1 m height over 5 s (rest to rest).
PATH = PiecewisePolynomial.CubicWithContinuousSecondDerivatives(
    [0.0, 2.5, 5.0], np.array([[0.0, 0.5, 1.0], [0.0, 0.0, 0.0], [1.0, 1.0, 1.0]]),
    np.zeros(3), np.zeros(3),
)
QUIET = dict(force_noise_N=0.0, tremor_amplitude_N=0.0)


def run_fixed_handle(params: HumanParams, p_handle, v_handle=(0.0, 0.0, 0.0), t_end=1.0):
    """Human facing a handle held still at ``p_handle``; returns (times, forces (3×N), s_h)."""
    builder = DiagramBuilder()
    human = builder.AddSystem(SimulatedHuman(PATH, params))
    pose = builder.AddSystem(ConstantValueSource(Value(RigidTransform(np.asarray(p_handle)))))
    vel = builder.AddSystem(ConstantVectorSource(np.concatenate([np.zeros(3), v_handle])))
    builder.Connect(pose.get_output_port(), human.GetInputPort("handle_pose"))
    builder.Connect(vel.get_output_port(), human.GetInputPort("handle_velocity"))
    f_log = builder.AddSystem(VectorLogSink(3, params.period_s))
    s_log = builder.AddSystem(VectorLogSink(1, params.period_s))
    builder.Connect(human.GetOutputPort("force"), f_log.get_input_port())
    builder.Connect(human.GetOutputPort("intended_s"), s_log.get_input_port())
    sim = Simulator(builder.Build())
    sim.AdvanceTo(t_end)
    ctx = sim.get_context()
    f = f_log.FindLog(ctx)
    spatial = human.GetOutputPort("spatial_force").Eval(human.GetMyContextFromRoot(ctx))
    np.testing.assert_array_equal(spatial[:3], np.zeros(3))
    np.testing.assert_array_equal(
        spatial[3:], human.GetOutputPort("force").Eval(human.GetMyContextFromRoot(ctx))
    )
    return f.sample_times(), f.data(), s_log.FindLog(ctx).data()[0]


def test_at_rest_on_the_path_it_only_carries_its_share():
    times, f, s_h = run_fixed_handle(HumanParams(**QUIET), [0.0, 0.0, 1.0], t_end=0.6)
    assert np.all(times < HumanParams().ready_time_s)
    np.testing.assert_allclose(f, np.tile([[0.0], [0.0], [HALF_LIP_WEIGHT_N]], f.shape[1]),
                               atol=1e-12)
    assert HALF_LIP_WEIGHT_N == pytest.approx(29.43)
    np.testing.assert_array_equal(s_h, 0.0)   # still getting ready


def test_pushes_along_the_path_when_the_part_lags_and_stops_at_max_lead():
    params = HumanParams(**QUIET, max_lead_m=0.08)
    times, f, s_h = run_fixed_handle(params, [0.0, 0.0, 1.0], t_end=6.0)
    push = f[0]   # the path runs along +x_W
    assert np.all(push[times < params.ready_time_s] == 0.0)
    assert push.max() > 20.0                       # a firm push
    assert np.all(np.linalg.norm(f, axis=0) <= params.max_force_N + 1e-9)
    assert np.all(np.diff(s_h) >= 0.0)
    # It does not run away from the part: it stops when the lead reaches max_lead_m.
    lead = PATH.value(s_h[-1])[0, 0]
    assert lead == pytest.approx(params.max_lead_m, abs=0.01)
    assert push[-1] == pytest.approx(params.stiffness_N_m * lead, rel=0.05)


def test_pulls_back_when_the_part_runs_ahead_of_its_intention():
    params = HumanParams(**QUIET)
    p_ahead = PATH.value(2.5)[:, 0]   # handle 0.5 m ahead while the person is getting ready
    times, f, _ = run_fixed_handle(params, p_ahead, v_handle=(0.2, 0.0, 0.0), t_end=0.5)
    after_delay = times >= params.reaction_delay_s + params.period_s
    assert np.all(f[0, after_delay] < -20.0)   # pulls against the motion (+x)
    assert np.all(np.linalg.norm(f, axis=0) <= params.max_force_N + 1e-9)


def test_reaction_delay():
    params = HumanParams(**QUIET, reaction_delay_s=0.15)
    times, f, _ = run_fixed_handle(params, [0.0, 0.05, 1.0], t_end=0.4)   # 5 cm off the path
    before = times < 0.15 - 1e-9
    assert np.all(f[1, before] == 0.0)
    np.testing.assert_allclose(f[1, ~before & (times > 0.151)], -params.stiffness_N_m * 0.05)


def test_pull_back_variant_pulls_against_the_path():
    params = HumanParams.pull_back(**QUIET)
    assert params.pace == 0.0 and params.pull_back_N > 0
    _, f, s_h = run_fixed_handle(params, [0.0, 0.0, 1.0], t_end=2.0)
    np.testing.assert_allclose(f[0, 1:], -params.pull_back_N)   # from the first update on
    np.testing.assert_array_equal(s_h, 0.0)


def test_deterministic_for_a_seed_noise_and_tremor_present():
    a = run_fixed_handle(HumanParams(seed=1), [0.0, 0.0, 1.0], t_end=0.5)[1]
    b = run_fixed_handle(HumanParams(seed=1), [0.0, 0.0, 1.0], t_end=0.5)[1]
    c = run_fixed_handle(HumanParams(seed=2), [0.0, 0.0, 1.0], t_end=0.5)[1]
    np.testing.assert_array_equal(a, b)
    assert np.max(np.abs(a - c)) > 0.1
    noise = a - np.array([[0.0], [0.0], [HALF_LIP_WEIGHT_N]])
    expected_std = math.sqrt(0.5**2 + 0.3**2 / 2)   # white noise + sinusoidal tremor
    assert np.std(noise) == pytest.approx(expected_std, rel=0.25)


@SLOW
@given(
    p=st.lists(st.floats(-100, 100), min_size=3, max_size=3),
    v=st.lists(st.floats(-100, 100), min_size=3, max_size=3),
    seed=st.integers(0, 2**31),
)
def test_force_is_bounded_for_any_handle_state(p, v, seed):
    params = HumanParams(seed=seed, ready_time_s=0.0, ramp_time_s=0.1, max_force_N=60.0)
    _, f, _ = run_fixed_handle(params, p, v_handle=v, t_end=0.3)
    assert np.all(np.isfinite(f))
    assert np.all(np.linalg.norm(f, axis=0) <= 60.0 + 1e-9)


def test_non_finite_handle_state_does_not_produce_nan():
    _, f, _ = run_fixed_handle(HumanParams(**QUIET, reaction_delay_s=0.0), [0.0, 0.0, 1.0],
                               v_handle=(np.nan, 0.0, 0.0), t_end=0.2)
    assert np.all(np.isfinite(f))


@pytest.mark.parametrize(
    ("changes", "field"),
    [({"period_s": 0.0}, "period_s"), ({"stiffness_N_m": -1.0}, "stiffness_N_m"),
     ({"placement_pace": 1.5}, "placement_pace"), ({"seed": -3}, "seed"),
     ({"max_force_N": math.nan}, "max_force_N"), ({"max_lead_m": 0.0}, "max_lead_m")],
)
def test_bad_parameters_are_refused(changes, field):
    with pytest.raises(CowliftError, match=field):
        SimulatedHuman(PATH, HumanParams(**changes))
