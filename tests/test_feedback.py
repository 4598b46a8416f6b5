"""Closed-loop DMP gaits on MJX: without feedback the open-loop episode, a phase reset
lands on its phase, phase coupling pulls the phase to the stepping's at the Kuramoto
rate, and the training tasks and the command take the choice."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("brax.envs")
from jaxdmp_envs import feedback, quadruped, walker  # noqa: E402

from jaxdmp import cli, tasks, training  # noqa: E402

N = 150  # control steps (1.5 s): a few steps of the walker, quick compiles
SHORT = walker.GaitConfig(t_max=N * 0.01)


@pytest.fixture(scope="module")
def env():
    return walker.Walker()


@pytest.fixture(scope="module")
def loops(env):
    loop = walker.gait_loop(env, kind="phase_reset", cfg=SHORT)
    return {k: dataclasses.replace(loop, feedback=k) for k in feedback.FEEDBACKS}


@pytest.fixture(scope="module")
def episodes(env, loops):
    """The hand-tuned start closed loop: (Episode, targets, phase, touchdown)."""
    w = jnp.asarray(walker.hand_tuned_weights())
    return {k: jax.tree.map(np.asarray, jax.jit(
        lambda w, loop=loops[k]: feedback.episode(env, env.sys, loop, w, N))(w))
        for k in ("phase_reset", "phase_coupling")}


def test_set_phases_are_the_start_gaits_touchdown_phases(loops):
    left, right = loops["phase_reset"].foot_phase
    assert 0.0 <= left < 2 * math.pi
    np.testing.assert_allclose(np.mod(right - left, 2 * math.pi), math.pi, atol=1e-9)


def test_without_feedback_the_targets_are_the_open_loop_ones(env, loops, episodes):
    w = jnp.asarray(walker.hand_tuned_weights())
    q_open = walker.gait_targets(w, N, env.dt)
    q, phase = feedback.open_loop_targets(loops["none"], w, N)
    np.testing.assert_allclose(q, q_open, atol=1e-4)
    np.testing.assert_allclose(np.diff(np.unwrap(phase)), env.dt / walker.TAU, rtol=1e-4)
    # closed loop, the same until the first touchdown
    _, q_reset, _, td = episodes["phase_reset"]
    first = np.argmax(td.any(axis=1))
    assert first > 0
    np.testing.assert_allclose(q_reset[:first + 1], q_open[:first + 1], atol=1e-4)


def test_phase_reset_lands_on_the_feet_phases(env, loops, episodes):
    _, _, phase, td = episodes["phase_reset"]
    k, j = np.nonzero(td)
    assert len(k) >= 3 and set(j) == {0, 1}  # both feet step
    np.testing.assert_allclose(phase[k], np.asarray(loops["phase_reset"].foot_phase)[j],
                               atol=1e-6)
    # between touchdowns the phase runs at 1 / tau
    rate = np.diff(np.unwrap(phase)) / env.dt
    free = ~td[1:].any(axis=1)
    np.testing.assert_allclose(rate[free], 1.0 / walker.TAU, rtol=1e-4)


def test_phase_coupling_pulls_the_phase_at_the_kuramoto_rate(env, loops, episodes):
    """After a touchdown the measured phase runs at 1 / tau from the foot's phase, and
    psi = phi - phi_measured follows tau dpsi = -k sin(psi): tan(psi / 2) decays as
    exp(-k t / tau)."""
    loop = loops["phase_coupling"]
    _, _, phase, td = episodes["phase_coupling"]
    k, j = np.nonzero(td)
    start, stop = k[0], k[1]
    steps = np.arange(start, stop)
    measured = loop.foot_phase[j[0]] + (steps - start) * env.dt / walker.TAU
    psi = np.angle(np.exp(1j * (phase[steps] - measured)))
    t = (steps - start) * env.dt
    # psi starts where the phase was when the foot landed, and decays
    expected = 2 * np.arctan(np.tan(psi[1] / 2) * np.exp(-loop.gain * (t - t[1]) / walker.TAU))
    assert stop - start > 5 and abs(psi[-1]) < abs(psi[1])
    np.testing.assert_allclose(psi[1:], expected[1:], atol=0.02 + 0.02 * abs(psi[1]))


def test_quadruped_loop_without_feedback_is_the_open_loop_trot():
    env = quadruped.Quadruped()
    g = quadruped.gait("trot")
    loop = quadruped.gait_loop(env, g, "none", quadruped.GaitConfig(t_max=0.5))
    w = jnp.asarray(quadruped.oscillator_weights(g))
    q, _ = feedback.open_loop_targets(loop, w, 50)
    np.testing.assert_allclose(q, quadruped.gait_targets(g, w, 50, env.dt), atol=1e-4)
    # the diagonal pairs' touchdowns set phases half a cycle apart
    lf, rf, lh, rh = loop.foot_phase
    assert lf == rh and rf == lh
    np.testing.assert_allclose(np.mod(rf - lf, 2 * math.pi), math.pi, atol=1e-9)


def test_closed_loop_tasks_and_the_command(tmp_path):
    task = tasks.make("walker", t_max=1.0, feedback="phase_reset")
    assert "closed loop (phase_reset)" in task.describe
    costs = jax.jit(jax.vmap(task.cost, in_axes=(0, None)))(
        jnp.stack([task.x0, task.x0 * 0.9]), jax.random.key(0))
    assert costs.shape == (2,) and np.all(np.isfinite(costs))
    with pytest.raises(ValueError, match="MJX"):
        tasks.make("walker", physics="native", feedback="phase_reset")
    with pytest.raises(ValueError, match="feedback"):
        tasks.make("quadruped", feedback="nope")
    out = str(tmp_path / "run")
    assert cli.main(["--env", "walker", "--physics", "native", "--feedback", "phase_reset",
                     "--out", out, "--no-progress"]) == 2
    assert cli.main(["--env", "toy", "--feedback", "phase_reset", "--out", out,
                     "--no-progress"]) == 2
    assert cli.main(["--env", "quadruped", "--physics", "native", "--randomize", "--out", out,
                     "--no-progress"]) == 2
    assert cli.main(["--env", "toy", "--randomize", "--out", out, "--no-progress"]) == 2


def test_closed_loop_outputs_show_the_gait_on_rough_ground(tmp_path):
    """A closed-loop task's outputs add the gait on the evaluation's first rough ground:
    its joint trajectories, plot and video, on a ground that changes the motion (the
    heightfield's contacts differ from the floor's even where it is flat, so the two
    episodes part from the first steps on)."""
    task = tasks.make("walker", t_max=3.0, feedback="phase_reset")
    paths = task.save_outputs(task.x0, str(tmp_path), training.Jit())
    names = {p.rsplit("/", 1)[-1] for p in paths}
    assert {"trajectories.npz", "rough_trajectories.npz", "rough_joint_trajectories.png"} <= names
    flat, rough = (np.load(tmp_path / f) for f in ("trajectories.npz", "rough_trajectories.npz"))
    assert flat["qpos"].shape == rough["qpos"].shape
    assert flat["qpos"][-1, 0] > 1.2  # past the flat start and the ramp, onto the rough ground
    assert np.all(np.isfinite(rough["qpos"])) and rough["qpos"][-1, 0] > 1.2
    assert np.max(np.abs(rough["qpos"][-1] - flat["qpos"][-1])) > 1e-2
    if "gait.mp4" in names:  # where there is offscreen OpenGL: the heightfield is drawn
        import imageio.v2 as imageio

        assert "rough_gait.mp4" in names
        a, b = (imageio.mimread(tmp_path / f) for f in ("gait.mp4", "rough_gait.mp4"))
        assert np.mean(np.abs(a[-1].astype(float) - b[-1].astype(float))) > 1.0
