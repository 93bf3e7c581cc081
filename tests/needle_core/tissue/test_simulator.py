"""TissueSimulator: input checks, energy, joint loads, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest

from needle_core.errors import ConfigError, InputError
from needle_core.kinematics import forward_kinematics, jacobian
from needle_core.profiles import load_profile
from needle_core.tissue.profile import load_tissue_profile
from needle_core.tissue.simulator import SimConfig, TissueSimulator, generalised_force

RIG = load_profile("prototype")
LIVER = load_tissue_profile("liver")


def _sim(**kw) -> TissueSimulator:
    return TissueSimulator(rig=RIG, tissue=LIVER, config=SimConfig(**kw))


def _insert(sim: TissueSimulator, *, to_m: float, dt: float = 2e-3, v: float = 0.003) -> float:
    t = 0.0
    while v * t < to_m:
        sim.step(t, [v * t, 0.0, 0.0], [v, 0.0, 0.0])
        t += dt
    return t


@pytest.mark.parametrize(
    ("q", "qd", "field"),
    [
        ([0.0, math.nan, 0.0], [0.0, 0.0, 0.0], "q"),
        ([0.0, 0.0, 0.0], [0.0, 0.0, math.inf], "qd"),
        ([0.0, 0.0], [0.0, 0.0, 0.0], "q"),
    ],
)
def test_bad_joint_values_name_the_field(q, qd, field) -> None:
    sim = _sim()
    with pytest.raises(InputError) as e:
        sim.step(0.0, q, qd)
    assert e.value.field == field


def test_time_must_not_go_backwards_or_be_nan() -> None:
    sim = _sim()
    sim.step(1.0, [0.0] * 3, [0.0] * 3)
    with pytest.raises(InputError) as e:
        sim.step(0.5, [0.0] * 3, [0.0] * 3)
    assert e.value.field == "t_s" and "backwards" in str(e.value)
    with pytest.raises(InputError) as e:
        sim.step(math.nan, [0.0] * 3, [0.0] * 3)
    assert e.value.field == "t_s"
    # A rejected step leaves the state as it was: the next good step works.
    assert sim.step(1.001, [0.0] * 3, [0.0] * 3).t_s == 1.001


def test_config_is_validated() -> None:
    with pytest.raises(ConfigError) as e:
        SimConfig(rate_hz=0.0)
    assert e.value.field == "rate_hz"


def test_no_energy_is_created_while_the_needle_swings_in_tissue() -> None:
    sim = _sim()
    t = _insert(sim, to_m=0.045)
    start = sim.last
    assert start.phase == "punctured" and start.inserted_length_m > 0.03
    dt = 1e-3
    amp = math.radians(1.0)
    dissipated = [start.tissue_dissipated_j]
    margin = []
    stored = []
    x = 0.003 * (t - 2e-3)
    for k in range(1, 4001):
        tk = t + k * dt
        w = 2 * math.pi * 0.5
        q = [x, 0.0, amp * math.sin(w * k * dt)]
        qd = [0.0, 0.0, amp * w * math.cos(w * k * dt)]
        o = sim.step(tk, q, qd)
        dissipated.append(o.tissue_dissipated_j)
        stored.append(o.tissue_stored_energy_j)
        # Work done by the needle on the tissue covers what is stored plus what is dissipated.
        margin.append(
            (o.work_on_tissue_j - start.work_on_tissue_j)
            - (o.tissue_stored_energy_j - start.tissue_stored_energy_j)
            - (o.tissue_dissipated_j - start.tissue_dissipated_j)
        )
    assert np.all(np.diff(dissipated) >= 0.0)
    assert dissipated[-1] > dissipated[0]
    assert min(margin) >= -1e-12
    # Stored energy bounded by the instantaneous stiffness at the largest swing.
    layer = LIVER.layers[1].lateral
    u_max = amp * sum(RIG.geometry.link_lengths_m[-1:])
    bound = 0.5 * (layer.e1_n_per_m2 + layer.e2_n_per_m2) * u_max**2 * 0.06
    assert max(stored) <= bound
    assert max(stored) > 0.0
    assert sim.last.work_on_tissue_j - start.work_on_tissue_j > 0.0


def test_generalised_force_of_a_tip_force_is_j_transpose_f() -> None:
    q = np.array([0.01, 0.07, -0.11])
    fk = forward_kinematics(RIG.geometry.lengths_m, q)
    f = np.array([-0.94, 0.2])
    tau = generalised_force(
        fk.joints_m,
        points_m=np.array([[fk.tip.x_m, fk.tip.y_m]]),
        forces_n=f[None, :],
        link_of_point=np.array([1], dtype=np.intp),
    )
    assert np.allclose(tau, jacobian(RIG.geometry.lengths_m, q).T @ f, rtol=1e-12, atol=1e-15)


def test_stage_load_and_wrench_carry_the_axial_force() -> None:
    sim = _sim()
    _insert(sim, to_m=0.03)
    o = sim.last
    assert o.stage_load_n == pytest.approx(o.axial_force_n)
    assert o.wrench_xy_n[0] == pytest.approx(-o.axial_force_n)
    assert o.joint_load[0] == pytest.approx(-o.stage_load_n)
    assert o.stage_load_n == pytest.approx(0.94 + 11.5 * o.inserted_length_m, rel=1e-6)


def test_runs_are_deterministic() -> None:
    def run() -> list[tuple[float, float]]:
        sim = _sim()
        out = []
        for k in range(0, 9000, 3):
            t = k * 1e-3
            q = [0.003 * t, math.radians(2) * (math.cos(0.39 * t) - 1), math.radians(2) * (1 - math.cos(0.785 * t))]
            out.append((sim.step(t, q, [0.003, 0.0, 0.0]).tip.y_m, sim.last.lateral_force_n))
        return out

    assert run() == run()
