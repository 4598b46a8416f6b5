"""The perturbation and terrain suite: conditions against closed forms (a push's impulse,
a slope's gravity, a mass change), the nominal condition against the tasks' episode,
the rough ground's statistics, and the robustness script end to end."""

import json
import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

pytest.importorskip("brax.envs")
from jaxdmp_envs import robustness, trained, walker  # noqa: E402
from mujoco import mjx  # noqa: E402
from shared import SHORT, walker_env, walker_physics  # noqa: E402

from jaxdmp import tasks  # noqa: E402

N = SHORT.n_steps  # control steps (1 s), as the other files' short walker episodes
MU = 0.002  # nearly frictionless feet (float32 pyramidal cones turn NaN below about 1e-3)


@pytest.fixture(scope="module")
def env():
    return walker_env()


@pytest.fixture(scope="module")
def trunk(env):
    return robustness.body_id(env.mj_model, "torso")


@pytest.fixture(scope="module")
def run(env, trunk):
    """``run(sys, targets, conditions) -> Episode`` batched over the conditions."""
    f = jax.jit(jax.vmap(lambda s, q, c: robustness.episode(env, s, q, c, trunk),
                         in_axes=(None, None, 0)))
    return lambda sys, q, c: jax.tree.map(np.asarray, f(sys, q, c))


def standing(n: int = N) -> jnp.ndarray:
    return jnp.tile(jnp.asarray(walker.STAND, jnp.float32), (n + 1, 1))


def com_velocity(env, ep, k: int) -> float:
    """The centre of mass's x velocity (m/s) over control step k, from the ``com``
    sensor."""
    x = env.sensor(ep.sensordata, "com")[..., 0]
    return (x[..., k + 1] - x[..., k]) / env.dt


@pytest.fixture(scope="module")
def conditions(env):
    """Nominal; nearly frictionless (mu = :data:`MU`) with a push, with the push at 1.2
    times the mass, and on a 6 degree slope."""
    m = env.mj_model
    slippery = np.full(m.npair, MU, np.float32)
    push = robustness.push_condition(m, walker.ROBOT.suite, 0.3, 0.2, env.dt)
    push = push._replace(friction=slippery)
    slope = robustness.nominal(m)._replace(gravity=robustness.slope_gravity(9.81, 6.0))
    return [robustness.nominal(m), push,
            push._replace(mass_scale=np.full(m.nbody, 1.2, np.float32)),
            slope._replace(friction=slippery)]


@pytest.fixture(scope="module")
def episodes(env, run, conditions):
    """The hand-tuned gait under the nominal condition, the others standing still."""
    q = walker.gait_targets(jnp.asarray(walker.hand_tuned_weights()), N, env.dt)
    gait = run(env.sys, q, robustness.stack(conditions))
    still = run(env.sys, standing(), robustness.stack(conditions))
    return q, gait, still


def test_nominal_condition_is_the_tasks_episode(env, episodes):
    q, gait, _ = episodes
    ref = walker_physics()(q)  # walker.episode's physics, as the other files run it
    np.testing.assert_allclose(gait.qpos[0], ref.qpos, atol=1e-4)
    np.testing.assert_allclose(gait.sensordata[0], ref.sensordata, atol=1e-4)


def test_late_speed_tells_walking_from_standing_and_going_back(env, episodes, script):
    """The suite's late speed is the root's mean forward speed over the episode's second
    half: exactly ``v`` for a root that moves at ``v`` m/s (the standing robot's record
    with its root's x set to ``v t``). An episode walks when it survives at a late speed
    of at least the walking speed: the robot standing on the floor survives the second
    but does not walk (it rocks back on its arc feet), nor does one going backwards, nor
    one that fell (standing on a 6 degree slope). The hand-tuned gait advances."""
    _, gait, still = episodes
    t_max = N * env.dt
    walks = script("robustness").walks

    def measured(eps, k=4):
        eps = jax.tree.map(jnp.asarray, eps)
        pick = lambda i: jax.tree.map(lambda a: a[i], eps)  # noqa: E731
        return jax.tree.map(np.asarray, robustness.evaluate(env, pick, jnp.arange(k), t_max))

    m = measured(still)
    assert m["survived"][0] and m["late_speed_mps"][0] < 0.0
    assert not m["survived"][3]
    assert not walks(m["survived"], m["late_speed_mps"], 0.2)[[0, 3]].any()
    speeds = np.array([0.5, 0.0, -0.3], np.float32)
    t = np.arange(N + 1, dtype=np.float32) * np.float32(env.dt)
    qpos = np.repeat(still.qpos[:1], 3, axis=0)
    qpos[:, :, 0] = speeds[:, None] * t
    moved = still._replace(qpos=qpos, sensordata=np.repeat(still.sensordata[:1], 3, axis=0),
                           ok=np.repeat(still.ok[:1], 3, axis=0))
    m = measured(moved, 3)
    assert m["survived"].all()
    np.testing.assert_allclose(m["late_speed_mps"], speeds, atol=1e-5)
    np.testing.assert_array_equal(walks(m["survived"], m["late_speed_mps"], 0.2),
                                  [True, False, False])
    g = measured(gait, 1)
    x = gait.qpos[0, :, 0]
    np.testing.assert_allclose(g["late_speed_mps"][0], (x[N] - x[N // 2]) / (t_max / 2),
                               rtol=1e-5)
    assert g["survived"][0] and g["late_speed_mps"][0] > 0.0


def test_push_slope_and_mass_follow_newton_without_friction(env, conditions, episodes):
    """With sliding feet on a flat floor, the horizontal forces on the robot are the
    push (or gravity's component along a slope) and Coulomb friction, so the centre
    of mass's x velocity changes by ``(F / M - mu g) T`` during a push, by ``(F / (1.2
    M) - mu g) T`` at 1.2 times the mass, and by ``-g (sin(theta) - mu cos(theta)) t``
    on a slope (a block sliding down an incline)."""
    ep = episodes[2]
    start, stop = conditions[1].push_window
    assert stop - start == round(robustness.PUSH_DURATION / env.dt)
    before, after = com_velocity(env, ep, start - 2), com_velocity(env, ep, stop + 1)
    friction = MU * 9.81 * robustness.PUSH_DURATION
    np.testing.assert_allclose((after - before)[1:3], [0.3 - friction, 0.3 / 1.2 - friction],
                               rtol=0.02)
    v = com_velocity(env, ep, 40)
    t = 40.5 * env.dt  # the step's midpoint
    theta = math.radians(6.0)
    np.testing.assert_allclose(v[3], -9.81 * (math.sin(theta) - MU * math.cos(theta)) * t,
                               rtol=0.02)


def test_rough_ground_has_its_roughness_and_a_flat_start(env):
    s = walker.ROBOT.suite
    tm = robustness.terrain_model(env, s)
    assert tm.npair == env.mj_model.npair
    terrain = mjx.put_model(tm)  # MJX takes the heightfield pairs
    assert terrain.hfield_data.shape == (int(tm.hfield_nrow[0] * tm.hfield_ncol[0]),)
    a = robustness.rough_heights(tm, s, 0.02, seed=0)
    np.testing.assert_array_equal(a, robustness.rough_heights(tm, s, 0.02, seed=0))
    assert not np.array_equal(a, robustness.rough_heights(tm, s, 0.02, seed=1))
    z = (a.reshape(tm.hfield_nrow[0], tm.hfield_ncol[0]) - 0.5) * robustness.TERRAIN_RANGE
    x = np.linspace(s.extent[0], s.extent[1], tm.hfield_ncol[0])
    np.testing.assert_array_equal(z[:, np.abs(x) < robustness.FLAT_START], 0.0)
    far = z[:, np.abs(x) > robustness.FLAT_START + robustness.RAMP]
    np.testing.assert_allclose(np.sqrt(np.mean(far**2)), 0.02, rtol=0.15)
    assert np.all((a > 0.0) & (a < 1.0))  # never clipped
    np.testing.assert_array_equal(z[0], z[-1])  # the walker's ground is planar


def test_terrain_model_flat_ground_holds_the_robot_like_the_floor(env, run, episodes):
    tm = robustness.terrain_model(env, walker.ROBOT.suite)
    c = robustness.nominal(tm, np.full(tm.hfield_data.shape, 0.5, np.float32))
    on_field = run(mjx.put_model(tm), standing(), robustness.stack([c]))
    on_floor = episodes[2]
    com = env.sensor(on_field.sensordata, "com")[0, -1]
    np.testing.assert_allclose(com, env.sensor(on_floor.sensordata, "com")[0, -1], atol=5e-3)


def test_videos_show_the_rough_ground_with_the_same_physics(env):
    tm, _, _ = robustness.rough_ground(env, walker.ROBOT.suite)
    m = robustness.shown(tm)
    floor, terrain = (mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in ("floor", "terrain"))
    assert m.geom_rgba[floor, 3] == 0.0 and tm.geom_rgba[floor, 3] == 1.0  # a copy
    np.testing.assert_array_equal(m.geom_rgba[terrain], np.float32(robustness.TERRAIN_RGBA))
    np.testing.assert_array_equal(m.hfield_data, tm.hfield_data)
    d, e = mujoco.MjData(m), mujoco.MjData(tm)
    for data in (d, e):
        data.qpos[1] = 0.05  # dropped onto the rough ground
        mujoco.mj_step(m if data is d else tm, data, nstep=100)
    np.testing.assert_array_equal(d.qpos, e.qpos)


def test_suite_lists_every_group(env):
    names, flat, rough_names, rough, tm = robustness.suite(env, walker.ROBOT.suite)
    s = walker.ROBOT.suite
    assert names[0] == ("nominal", "nominal")
    groups = [g for g, _ in names + rough_names]
    n_push = 2 * len(s.pushes) * len(s.push_times)
    assert groups.count("push") == n_push and groups.count("slope") == len(s.slopes_deg)
    assert groups.count("rough") == len(s.roughness) * len(s.terrain_seeds)
    assert flat.gravity.shape == (len(names), 3) and rough.hfield.shape[0] == len(rough_names)
    assert np.all(flat.push_window[:, 1] <= round(10.0 / env.dt))


def test_script_reports_survival_per_condition(tmp_path, script):
    w = tmp_path / "w.npy"
    np.save(w, walker.hand_tuned_weights())
    out = tmp_path / "r.json"
    assert script("robustness").main(["--env", "walker", "--params", str(w), str(w),
                                      "--groups", "nominal,slope", "--out", str(out),
                                      "--t-max", "0.5"]) == 0
    r = json.loads(out.read_text())
    assert [c["group"] for c in r["conditions"]] == ["nominal"] + ["slope"] * 4
    assert 0.0 <= r["overall_survival"] <= 1.0
    assert np.asarray(r["per_gait"]["survived"]).shape == (2, 5)
    # the same gait twice: the same outcome
    assert r["per_gait"]["distance_m"][0] == r["per_gait"]["distance_m"][1]
    assert set(r["survival_by_group"]) == {"nominal", "slope"}
    assert r["start_speed_mps"] == 0.0
    # walking: the episodes that survived and still advance, at half the criterion's speed
    assert r["walking_speed_mps"] == pytest.approx(0.5 * walker.CRITERION.speed)
    survived, walking = (np.asarray(r["per_gait"][k]) for k in ("survived", "walking"))
    late = np.asarray(r["per_gait"]["late_speed_mps"])
    np.testing.assert_array_equal(walking, survived & (late >= r["walking_speed_mps"]))
    assert r["overall_walking"] == pytest.approx(walking.mean())
    assert r["walking_by_group"]["slope"] == pytest.approx(walking[:, 1:].mean())
    anywhere = tmp_path / "anywhere.json"  # a speed no episode falls short of: walking = survival
    assert script("robustness").main(["--env", "walker", "--params", str(w), "--groups",
                                      "nominal,slope", "--out", str(anywhere), "--t-max", "0.5",
                                      "--walking-speed", "-100"]) == 0
    anywhere = json.loads(anywhere.read_text())
    assert anywhere["per_gait"]["walking"] == anywhere["per_gait"]["survived"]
    assert anywhere["overall_walking"] == anywhere["overall_survival"]
    # a running start: the same episodes from 0.5 m/s forward carry the robot further
    running = tmp_path / "running.json"
    assert script("robustness").main(["--env", "walker", "--params", str(w), "--groups",
                                      "nominal", "--out", str(running), "--t-max", "0.5",
                                      "--start-speed", "0.5"]) == 0
    moving = json.loads(running.read_text())
    assert moving["start_speed_mps"] == 0.5
    assert moving["per_gait"]["distance_m"][0][0] > r["per_gait"]["distance_m"][0][0] + 0.1
    for flag in ("--start-speed", "--walking-speed"):
        with pytest.raises(SystemExit) as e:
            script("robustness").main(["--env", "walker", "--params", str(w), flag, "nan",
                                       "--out", str(running)])
        assert e.value.code == 2
    # the experiment's table and plot compare such results side by side
    run = tmp_path / "seeds"
    for seed, hit in ((0, 120), (1, None)):
        (run / f"seed{seed}").mkdir(parents=True)
        (run / f"seed{seed}" / "result.json").write_text(json.dumps(
            {"env": "walker", "criterion_rollouts": hit,
             "reported_params": "mean" if hit is None else "champion",
             "reported_meets_criterion": hit is not None}))
    both = tmp_path / "both.json"
    assert script("robustness_experiment").main([
        "--result", f"a={out}", f"b={out}", "--runs", f"a={run},{run}", "--out", str(both),
        "--plot", str(tmp_path / "plot.png")]) == 0
    e = json.loads(both.read_text())["walker"]
    assert list(e) == ["a", "b"] and e["a"]["criterion_rollouts"] == [120, None, 120, None]
    assert e["a"]["reported"] == ["champion", "mean"] * 2
    assert e["a"]["reported_meets_criterion"] == [True, False] * 2
    assert e["b"]["survival_by_condition"] == [c["survival"] for c in r["conditions"]]
    assert e["a"]["overall_survival"] == r["overall_survival"]
    assert e["a"]["overall_walking"] == r["overall_walking"]
    assert e["b"]["walking_by_condition"] == [c["walking"] for c in r["conditions"]]
    assert (tmp_path / "plot.png").stat().st_size > 0
    # each bar: walking solid, the episodes that survive without walking hatched above it;
    # a result that does not count walking (written before it was counted): survival alone
    legacy = tmp_path / "legacy.json"
    legacy.write_text(json.dumps({k: v for k, v in r.items() if "walking" not in k}))
    experiment = script("robustness_experiment")
    fig = experiment.plot(experiment.collect([("a", str(out)), ("old", str(legacy))], []),
                          str(tmp_path / "walking.png"))
    walked, rest, old = fig.axes[0].containers
    survival = [c["survival"] for c in r["conditions"]]
    walking = [c["walking"] for c in r["conditions"]]
    assert [b.get_height() for b in walked] == pytest.approx(walking)
    assert [b.get_y() for b in rest] == pytest.approx(walking)
    assert [b.get_y() + b.get_height() for b in rest] == pytest.approx(survival)
    assert [b.get_height() for b in old] == pytest.approx(survival)
    assert rest[0].get_hatch() and not walked[0].get_hatch() and not old[0].get_hatch()
    # the plot may show some of the variants; one that names none is an error
    assert script("robustness_experiment").main([
        "--result", f"a={out}", f"b={out}", "--out", str(both),
        "--plot", str(tmp_path / "b.png"), "--plot-only", "b"]) == 0
    assert (tmp_path / "b.png").stat().st_size > 0
    # seeds run in batches pool into one variant; results of other conditions do not
    assert script("robustness_experiment").main([
        "--result", f"a={out}", f"ab={out},{out}", "--out", str(both)]) == 0
    e = json.loads(both.read_text())["walker"]
    assert e["ab"]["n_gaits"] == 2 * e["a"]["n_gaits"]
    assert e["ab"]["per_gait_survival"] == e["a"]["per_gait_survival"] * 2
    for k in ("overall_survival", "survival_by_condition", "survival_by_group",
              "overall_walking", "walking_by_condition", "walking_by_group"):
        assert e["ab"][k] == pytest.approx(e["a"][k])
    assert e["ab"]["per_gait_walking"] == e["a"]["per_gait_walking"] * 2
    with pytest.raises(SystemExit, match="cannot be pooled"):
        script("robustness_experiment").main(["--result", f"a={out},{running}", "--out",
                                              str(both)])
    with pytest.raises(SystemExit, match="cannot be pooled"):  # walking counted otherwise
        script("robustness_experiment").main(["--result", f"a={out},{tmp_path / 'anywhere.json'}",
                                              "--out", str(both)])
    with pytest.raises(SystemExit, match="names no --result"):
        script("robustness_experiment").main(["--result", f"a={out}", "--out", str(both),
                                              "--plot", str(tmp_path / "c.png"),
                                              "--plot-only", "c"])


def test_script_runs_balance_gaits_and_renders_a_condition(tmp_path, script):
    """A closed-loop gait with learned gains (a run's {weights, gains}) through the suite,
    and its video under one condition; an unknown condition is named."""
    from jaxdmp_envs import opengl

    run = tmp_path / "run"
    run.mkdir()
    np.savez(run / "best_params.npz", weights=walker.hand_tuned_weights(),
             gains=np.array([0.0, 0.0, 0.0, 0.2, 0.0, 0.0, 0.4], np.float32))
    (run / "result.json").write_text(json.dumps({"env": "walker"}))
    out = tmp_path / "r.json"
    flags = ["--env", "walker", "--feedback", "posture,placement", "--params", str(run),
             "--t-max", "0.5"]
    assert script("robustness").main(flags + ["--groups", "slope", "--out", str(out),
                                              "--criterion"]) == 0
    r = json.loads(out.read_text())
    assert np.asarray(r["per_gait"]["survived"]).shape == (1, 4)
    # the walking criterion from the nominal and the four pushed starts, as training's
    c = r["criterion"]
    assert np.asarray(c["starts_ok"]).shape == (1, 5) and len(c["start_speeds_mps"]) == 5
    assert c["met"] == [all(c["starts_ok"][0])]
    assert c["start_speeds_mps"][0] == 0.0 and c["start_speeds_mps"][-1] == walker.PUSH
    with pytest.raises(SystemExit, match="no condition"):
        script("robustness").main(flags + ["--video", "+7 deg", str(tmp_path / "v.gif")])
    if opengl.missing_message() is None:
        assert script("robustness").main(flags + ["--video", "+6 deg",
                                                  str(tmp_path / "v.gif")]) == 0
        assert (tmp_path / "v.gif").stat().st_size > 0


def test_script_sets_learned_gains_by_hand(tmp_path, script):
    """``--gain NAME=VALUE`` sets a learned gain, in its units, in every gait (the rest as
    trained); a gain the feedback does not learn, or a malformed item, is one line and
    exit 2."""
    from jaxdmp_envs import trained

    rb = script("robustness")
    _, _, loop = trained.gait("walker", "posture,placement", None, 0.5)
    stacked = dict(weights=np.zeros((2, 2, 8), np.float32),
                   gains=np.arange(14, dtype=np.float32).reshape(2, 7))
    out = rb.with_gains(stacked, loop, rb.parse_gains(["cd=0.5", "velocity_ref=-1"]))
    names = [g.name for g in loop.balance.gains]
    scale = {g.name: g.scale for g in loop.balance.gains}
    want = np.arange(14, dtype=np.float32).reshape(2, 7)
    want[:, names.index("cd")] = 0.5 / scale["cd"]
    want[:, names.index("velocity_ref")] = -1.0 / scale["velocity_ref"]
    np.testing.assert_array_equal(out["gains"], want)
    np.testing.assert_array_equal(stacked["gains"], np.arange(14).reshape(2, 7))  # a copy
    assert rb.with_gains(stacked, loop, {}) is stacked
    with pytest.raises(rb.GainError, match="k_lean is not a gain.*its gains: kp, kd"):
        rb.with_gains(stacked, loop, {"k_lean": 0.0})
    for bad, msg in ((["cd"], "NAME=VALUE"), (["cd=x"], "finite"), (["cd=nan"], "finite"),
                     (["cd=1", "cd=2"], "twice")):
        with pytest.raises(ValueError, match=msg):
            rb.parse_gains(bad)
    run = tmp_path / "run"
    run.mkdir()
    np.savez(run / "best_params.npz", weights=walker.hand_tuned_weights(),
             gains=np.zeros(7, np.float32))
    (run / "result.json").write_text(json.dumps({"env": "walker"}))
    flags = ["--env", "walker", "--feedback", "posture,placement", "--params", str(run),
             "--t-max", "0.5", "--out", str(tmp_path / "r.json")]
    for bad in (["--gain", "k_lean=1"], ["--gain", "cd"]):
        with pytest.raises(SystemExit) as e:
            rb.main(flags + bad)
        assert e.value.code == 2


def test_a_specialist_trains_on_one_named_condition(tmp_path, script, env):
    """``robustness.named`` finds a suite condition by its label, with the model it runs
    on; ``scripts/train_condition.py`` trains a gait on it alone and writes a run that
    ``scripts/robustness.py`` reads. It hands back its champion, the last mean that met
    the walking criterion on every condition, and the final mean when none did."""
    s = walker.ROBOT.suite
    c, model = robustness.named(env, s, "+6 deg")
    assert model is None
    np.testing.assert_allclose(c.gravity, robustness.slope_gravity(9.81, 6.0), rtol=1e-5)
    c, model = robustness.named(env, s, "2 cm, ground 1")
    assert model is not None and c.hfield.shape == (model.nhfielddata,)
    with pytest.raises(ValueError, match="no condition 'mu 9'.*mu 0.5"):
        robustness.named(env, s, "mu 9")
    # a slope off the suite, to train on, is made as the suite makes its own
    with pytest.raises(ValueError, match="no condition '\\+4.5 deg'"):
        robustness.named(env, s, "+4.5 deg")
    off, model = robustness.named(env, s, "+4.5 deg", any_slope=True)
    assert model is None
    np.testing.assert_allclose(off.gravity, robustness.slope_gravity(9.81, 4.5), rtol=1e-5)
    same = robustness.named(env, s, "+6.0 deg", any_slope=True)[0]
    for a, b in zip(same, robustness.named(env, s, "+6 deg")[0], strict=True):
        np.testing.assert_array_equal(a, b)
        assert a.dtype == b.dtype
    with pytest.raises(ValueError, match="no condition 'mu 9'"):
        robustness.named(env, s, "mu 9", any_slope=True)
    out = tmp_path / "up"
    flags = ["--env", "walker", "--condition", "+6 deg", "--t-max", "0.3", "--popsize", "4",
             "--generations", "2", "--out", str(out)]
    assert script("train_condition").main(flags) == 0
    r = json.loads((out / "result.json").read_text())
    assert r["condition"] == "+6 deg" and r["rollouts"] == 8 and np.isfinite(r["cost"])
    assert r["metrics"]["stable_time_s"] <= 0.3 + 1e-6
    assert (r["reported"], r["reported_generation"]) == ("mean", 2)  # 0.3 s walks nowhere
    assert r["met_by_condition"] == [False] and not r["meets_criterion_there"]
    walks = tmp_path / "walks"  # the hand-tuned gait, barely moved, walks on flat ground
    assert script("train_condition").main(["--env", "walker", "--condition", "nominal",
                                           "--t-max", "3", "--popsize", "4", "--sigma",
                                           "0.001", "--generations", "2", "--out",
                                           str(walks)]) == 0
    r_walks = json.loads((walks / "result.json").read_text())
    assert (r_walks["reported"], r_walks["reported_generation"]) == ("champion", 2)
    assert r_walks["met_by_condition"] == [True] and r_walks["meets_criterion_there"]
    assert trained.meets_there(str(walks)) and not trained.meets_there(str(out))
    w = trained.load_params(str(out), "walker")
    assert w.shape == np.shape(walker.hand_tuned_weights())
    with pytest.raises(ValueError, match="is a run of 'walker', not 'quadruped'"):
        trained.load_params(str(out), "quadruped")
    # a speed cap far above any speed charges nothing: the same run, cost for cost
    assert r["speed_cap"] is None
    assert script("train_condition").main(flags[:-1] + [str(tmp_path / "capped"),
                                                         "--speed-cap", "1e6",
                                                         "--report", "mean"]) == 0
    capped = json.loads((tmp_path / "capped" / "result.json").read_text())
    assert capped["speed_cap"] == 1e6 and capped["cost"] == r["cost"]
    assert capped["reported"] == "mean"
    with pytest.raises(SystemExit) as e:
        script("train_condition").main(flags[:-1] + [str(tmp_path / "x"), "--speed-cap", "0"])
    assert e.value.code == 2
    with pytest.raises(SystemExit, match="no condition"):
        script("train_condition").main(flags[:2] + ["--condition", "mu 9", "--out",
                                                     str(tmp_path / "x")])


def test_a_slope_gait_trains_inside_the_schedule(tmp_path, script):
    """``train_condition.py --scheduled-from RUN`` trains the gait that RUN's gait is
    scheduled with, on the mean cost of several slopes of one sign, and records the
    steepest as the run's slope (what ``--uphill`` reads); mixed signs are an error."""
    from jaxdmp_envs import trained

    flat = tmp_path / "flat"
    flat.mkdir()
    np.savez(flat / "best_params.npz", weights=walker.hand_tuned_weights(),
             gains=np.zeros(7, np.float32))
    (flat / "result.json").write_text(json.dumps({"env": "walker"}))
    out = tmp_path / "up"
    flags = ["--env", "walker", "--feedback", "posture,placement", "--scheduled-from",
             str(flat), "--t-max", "0.3", "--popsize", "4", "--generations", "2"]
    assert script("train_condition").main(flags + ["--condition", "+3 deg", "+6 deg",
                                                   "--out", str(out)]) == 0
    r = json.loads((out / "result.json").read_text())
    assert r["condition"] == "+6 deg" and r["conditions"] == ["+3 deg", "+6 deg"]
    assert r["scheduled_from"] == str(flat) and r["init"] == str(flat)
    x, slope = trained.load_slope_gait(str(out), "walker")
    assert slope == pytest.approx(np.deg2rad(6.0)) and x["gains"].shape == (7,)
    assert r["dead_band_deg"] == 0.0
    with pytest.raises(SystemExit, match="slopes of one sign"):
        script("train_condition").main(flags + ["--condition", "+3 deg", "-6 deg", "--out",
                                                str(tmp_path / "x")])
    with pytest.raises(SystemExit, match="not below the slope's"):
        script("train_condition").main(flags + ["--condition", "+3 deg", "--dead-band", "3",
                                                "--out", str(tmp_path / "x")])
    rest = ["--out", str(tmp_path / "x"), "--condition", "+3 deg"]
    for bad in (flags + rest + ["--dead-band", "wide"],  # and a band without a schedule:
                ["--env", "walker", "--feedback", "posture,placement", "--dead-band", "1"]
                + rest):
        with pytest.raises(SystemExit) as e:
            script("train_condition").main(bad)
        assert e.value.code == 2


def test_random_conditions_stay_in_the_suites_ranges(env):
    s = walker.ROBOT.suite
    tm = robustness.terrain_model(env, s)
    draw = jax.jit(jax.vmap(lambda k: robustness.sample(k, s, env.mj_model, tm, env.dt, 10.0)))
    c, rough = jax.tree.map(np.asarray, draw(jax.random.split(jax.random.key(0), 300)))
    again = jax.tree.map(np.asarray, draw(jax.random.split(jax.random.key(0), 300)))
    np.testing.assert_array_equal(c.hfield, again[0].hfield)  # same key, same condition
    m = env.mj_model
    g = float(np.linalg.norm(m.opt.gravity))
    slope = np.degrees(np.arctan2(-c.gravity[:, 0], -c.gravity[:, 2]))
    np.testing.assert_allclose(np.linalg.norm(c.gravity, axis=1), g, rtol=1e-5)
    assert np.all(np.abs(slope) <= 6.0 + 1e-4)
    assert np.all((c.mass_scale >= 0.8**2 - 1e-6) & (c.mass_scale <= 1.2**2 + 1e-6))
    assert np.all((c.friction >= 0.5) & (c.friction <= 1.5))
    assert np.all(np.abs(c.push[:, 0]) <= np.sum(m.body_mass) * 0.3 / 0.1 + 1e-3)
    assert np.all(c.push_window[:, 1] <= round(9.0 / env.dt) + 10)
    # one group per draw: each changes one thing, and every group is drawn
    changed = np.stack([np.abs(slope) > 1e-6, np.any(c.mass_scale != 1.0, axis=1),
                        np.any(c.friction != 1.0, axis=1), c.push[:, 0] != 0.0, rough], 1)
    assert np.all(changed.sum(1) <= 1) and np.all(changed.sum(0) > 30)
    assert np.all(c.hfield[~rough] == 0.5) and np.all((c.hfield >= 0) & (c.hfield <= 1))
    # rough grounds have the drawn roughness (up to the suite's largest)
    z = (c.hfield[rough] - 0.5) * robustness.TERRAIN_RANGE
    assert 0.0 < np.max(np.sqrt(np.mean(z**2, axis=1))) <= 1.3 * max(s.roughness)


def test_condition_weights_set_how_often_each_group_is_drawn(env):
    s = walker.ROBOT.suite
    tm = robustness.terrain_model(env, s)
    weights = robustness.group_weights({"slope": 4.0, "rough": 0.0})
    assert weights == (1.0, 1.0, 4.0, 1.0, 1.0, 0.0)
    draw = jax.jit(jax.vmap(lambda k: robustness.sample(k, s, env.mj_model, tm, env.dt, 10.0,
                                                        weights)))
    n = 2000
    c, rough = jax.tree.map(np.asarray, draw(jax.random.split(jax.random.key(1), n)))
    slope = np.abs(c.gravity[:, 0]) > 1e-6
    pushed = c.push[:, 0] != 0.0
    share = slope.mean()  # 4 of 8: binomial sd 0.011
    assert abs(share - 0.5) < 0.05 and not rough.any()
    assert abs(pushed.mean() - 0.125) < 0.03
    # every slope size still comes up, to the suite's largest
    g = np.linalg.norm(c.gravity[slope], axis=1)
    deg = np.degrees(np.arcsin(np.abs(c.gravity[slope, 0]) / g))
    assert deg.max() > 5.8 and deg.max() <= 6.0 + 1e-4
    for bad, match in (({"ice": 1.0}, "unknown group ice"), ({"slope": -1.0}, ">= 0"),
                       ({g: 0.0 for g in robustness.GROUPS}, "not all 0"),
                       ({"slope": float("inf")}, "finite")):
        with pytest.raises(ValueError, match=match):
            robustness.group_weights(bad)
    # the task: in its description and cache key; weights all alike are the plain draw
    task = tasks.make("walker", t_max=0.3, randomize=True, condition_weights={"slope": 3.0})
    plain = tasks.make("walker", t_max=0.3, randomize=True)
    assert "slope 3" in task.describe and task.cache_key != plain.cache_key
    alike = tasks.make("walker", t_max=0.3, randomize=True,
                       condition_weights={g: 2.0 for g in robustness.GROUPS})
    assert alike.cache_key == plain.cache_key and alike.describe == plain.describe
    with pytest.raises(ValueError, match="add --randomize"):
        tasks.make("walker", condition_weights={"slope": 3.0})


def test_randomized_training_cost(env):
    task = tasks.make("walker", t_max=0.3, randomize=True)
    assert "randomized" in task.describe
    cost = jax.jit(jax.vmap(task.cost, in_axes=(0, None)))
    x = jnp.stack([task.x0, 0.9 * task.x0])
    keys = [jax.random.key(i) for i in range(12)]
    s = walker.ROBOT.suite
    tm = robustness.terrain_model(env, s)
    rough_of = jax.jit(lambda k: robustness.sample(k, s, env.mj_model, tm, env.dt, 0.3)[1])
    draws = [bool(rough_of(jax.random.fold_in(k, 1))) for k in keys]
    rough, flat = keys[draws.index(True)], keys[draws.index(False)]
    for k in (rough, flat):
        j = np.asarray(cost(x, k))
        assert j.shape == (2,) and np.all(np.isfinite(j))
        np.testing.assert_array_equal(j, np.asarray(cost(x, k)))  # common random numbers
    with pytest.raises(ValueError, match="MJX"):
        tasks.make("quadruped", physics="native", randomize=True)
    # a randomized run reports the mean: its best cost is that of its easiest draw
    assert tasks.make("quadruped", t_max=0.3).final == "best"
    assert tasks.make("quadruped", t_max=0.3, randomize=True).final == "mean"


def test_several_conditions_average_and_a_fall_costs_its_penalty():
    """``conditions=K``: every candidate's cost is the mean of its K single-condition
    costs (:func:`jaxdmp_envs.task.condition_cost`), each from one of K keys split from
    the generation's; ``fall_penalty`` adds to each episode that falls; ``speed_cap``
    adds twice the plan's speed credit per m/s of mean speed above the cap."""
    from jaxdmp_envs import feedback as closed_loop
    from jaxdmp_envs import task as gait_tasks

    t_max = 1.5
    task = tasks.make("walker", t_max=t_max, randomize=True, conditions=2, fall_penalty=5.0)
    assert "2 per generation, a fall costs 5 more" in task.describe
    x = jnp.stack([task.x0, jnp.zeros_like(task.x0)])  # the walk, and a stand that falls
    key = jax.random.key(3)
    costs = np.asarray(jax.jit(jax.vmap(task.cost, in_axes=(0, None)))(x, key))
    p = gait_tasks.plan_of(walker.ROBOT, t_max=t_max)
    # jitted, so that the programs below trace each model's episode once between them
    # (the trunk's body id is static)
    on = jax.jit(closed_loop.recorded(p.env, None, p.targets, p.cfg.n_steps),
                 static_argnums=3)
    draw = robustness.randomized(p.env, walker.ROBOT.suite, t_max)

    @jax.jit
    def single(x, k, penalty):  # each candidate's cost of the one condition of key k
        return jax.vmap(gait_tasks.condition_cost(
            p, penalty, on, draw,
            lambda k: walker.PUSH * jax.random.uniform(k, (), minval=-1.0, maxval=1.0)),
            in_axes=(0, None))(x, k)

    keys = jax.random.split(key, 2)
    each = np.stack([np.asarray(single(x, k, 5.0)) for k in keys])
    np.testing.assert_allclose(costs, each.mean(axis=0), rtol=1e-5, atol=1e-5)
    falls = (each - np.stack([np.asarray(single(x, k, 0.0)) for k in keys])) / 5.0
    np.testing.assert_allclose(falls[:, 1], 1.0, atol=1e-5)  # the stand falls in both
    assert np.all(np.isin(np.round(falls, 4), [0.0, 1.0]))

    # the speed cap: the same episodes, each condition's cost plus 2 credit (v - cap)+
    cap = 0.2
    push = lambda k: walker.PUSH * jax.random.uniform(k, (), minval=-1.0, maxval=1.0)  # noqa: E731

    capped = gait_tasks.condition_cost(p, 0.0, on, draw, push, speed_cap=cap)

    @jax.jit
    def scored(x, k):  # each candidate's capped cost, cost and mean speed in condition k
        def one(w):
            run = lambda sys, c, trunk: on(w, sys, c, trunk, push(k))  # noqa: E731
            j, m = p.score(*draw(jax.random.fold_in(k, 1), run))
            return capped(w, k), j, m["speed_mps"]
        return jax.vmap(one)(x)

    assert p.speed_credit == pytest.approx(0.1 * t_max)  # the walker's 0.1 per m forward
    speeds = []
    for k in (keys[0], jax.random.key(4)):  # both episodes below the cap; the walk above
        jc, j, v = map(np.asarray, scored(x, k))
        np.testing.assert_allclose(jc, j + 2.0 * p.speed_credit * np.maximum(v - cap, 0.0),
                                   rtol=1e-5, atol=1e-5)
        speeds.append(v)
    assert np.all(speeds[0] < cap) and speeds[1][0] > cap

    # the friction cap: the same episodes, each condition's cost plus the share of its
    # single-support instants whose ground force needs more friction than the cap
    from jaxdmp_envs import friction

    on_f = closed_loop.recorded(p.env, None, p.targets, p.cfg.n_steps,
                                record=friction.recorder(p.env))
    frictioned = gait_tasks.condition_cost(p, 0.0, on_f, draw, push, friction_cap=0.4)
    weight = friction.weight_n(p.env.mj_model)

    @jax.jit
    def with_share(x, k):  # each candidate's cost with the cap, and its share above 0.4
        def one(w):
            run = lambda sys, c, trunk: on_f(w, sys, c, trunk, push(k))  # noqa: E731
            rec, _, got = draw(jax.random.fold_in(k, 1), run)
            return frictioned(w, k), gait_tasks.frictional(rec, got, weight, 0.4)
        return jax.vmap(one)(x)

    jf, share = map(np.asarray, with_share(x, keys[0]))
    np.testing.assert_allclose(jf, np.asarray(single(x, keys[0], 0.0)) + share,
                               rtol=1e-5, atol=1e-5)
    assert 0.0 < share[0] <= 1.0  # the walk leans on its friction; the stand falls at once
    capped_task = tasks.make("walker", t_max=t_max, randomize=True, speed_cap=cap)
    assert "speed above 0.2 m/s costs" in capped_task.describe
    assert capped_task.cache_key != tasks.make("walker", t_max=t_max, randomize=True).cache_key
    with pytest.raises(ValueError, match="add --randomize"):
        tasks.make("walker", speed_cap=0.5)
    with pytest.raises(ValueError, match="> 0"):
        tasks.make("walker", randomize=True, speed_cap=0.0)
    friction_task = tasks.make("walker", t_max=t_max, randomize=True, friction_cap=0.4)
    assert "single support needing friction above 0.4 costs" in friction_task.describe
    assert friction_task.cache_key != capped_task.cache_key
    with pytest.raises(ValueError, match="add --randomize"):
        tasks.make("walker", friction_cap=0.4)
    with pytest.raises(ValueError, match="friction coefficient > 0"):
        tasks.make("walker", randomize=True, friction_cap=0.0)
    with pytest.raises(ValueError, match="add --randomize"):
        tasks.make("walker", conditions=2)
    with pytest.raises(ValueError, match="whole number"):
        tasks.make("walker", randomize=True, conditions=0)


def test_the_terrain_model_keeps_the_robots_ids():
    """The rough-ground model adds its heightfield on a static body after the robot's, so
    that every body and geom the envs read by id (feet, trunk, contacts) keeps it."""
    import mujoco
    from jaxdmp_envs import walker

    env = walker.Walker()
    m, tm = env.mj_model, robustness.terrain_model(env, walker.ROBOT.suite)
    for kind, n in ((mujoco.mjtObj.mjOBJ_GEOM, m.ngeom), (mujoco.mjtObj.mjOBJ_BODY, m.nbody)):
        assert [mujoco.mj_id2name(tm, kind, i) for i in range(n)] == \
            [mujoco.mj_id2name(m, kind, i) for i in range(n)]
    np.testing.assert_array_equal(tm.geom_type[:m.ngeom], m.geom_type)
    assert tm.geom_type[-1] == mujoco.mjtGeom.mjGEOM_HFIELD


def test_train_seeds_starts_each_seed_from_its_own_run(script):
    """``train_seeds.py --init`` with ``{seed}`` goes on from each seed's earlier run."""
    ts = script("train_seeds")
    assert ts.init_for("runs/walker-x6/seed{seed}", 3) == "runs/walker-x6/seed3"
    assert ts.init_for("runs/walker-x6/seed0", 3) == "runs/walker-x6/seed0"


def test_script_schedules_each_gait_with_its_slope_runs(tmp_path, script):
    """``--uphill`` and ``--downhill`` (``trained.schedules``) pair each gait with a run
    trained on a slope (its slope read from the run's condition); a count that differs
    from the gaits', a run off the slopes or on the other direction's slope, is an
    error. A gait's entry None runs its flat gait in that direction, and
    ``--meeting-specialists`` (``trained.meeting``) puts None for each run that missed
    the criterion on its own condition."""

    def run(name, condition, gains=True, meets=True):
        d = tmp_path / name
        d.mkdir()
        w = np.full((2, 8), len(name), np.float32)
        arrays = dict(weights=w, gains=np.zeros(7, np.float32)) if gains else dict(params=w)
        np.savez(d / "best_params.npz", **arrays)
        (d / "result.json").write_text(json.dumps(
            {"env": "walker", "condition": condition, "meets_criterion_there": meets}))
        return str(d)

    flat = [dict(weights=np.zeros((2, 8), np.float32), gains=np.zeros(7, np.float32))] * 2
    up, down = run("up", "+6 deg"), run("down6", "-3 deg")
    out = trained.schedules(flat, [up, up], [down, down], "walker")
    assert len(out) == 2 and out[0]["up_slope"] == pytest.approx(np.deg2rad(6.0))
    assert out[0]["down_slope"] == pytest.approx(np.deg2rad(-3.0))
    np.testing.assert_array_equal(out[1]["down"]["weights"], np.full((2, 8), 5.0))
    only_up = trained.schedules(flat, [up, up], None, "walker")[0]
    np.testing.assert_array_equal(only_up["down"]["weights"], flat[0]["weights"])
    assert trained.schedules(flat, None, None, "walker") is flat
    with pytest.raises(ValueError, match="one run per --params gait"):
        trained.schedules(flat, [up], None, "walker")
    with pytest.raises(ValueError, match="slope up"):
        trained.schedules(flat, [down, down], None, "walker")
    with pytest.raises(ValueError, match="not a run on a slope"):
        trained.schedules(flat, [run("mu", "mu 0.5")] * 2, None, "walker")
    with pytest.raises(ValueError, match="no feedback gains"):
        trained.schedules(flat, [run("bare", "+6 deg", gains=False)] * 2, None, "walker")
    fell = run("fell", "+6 deg", meets=False)
    assert trained.meeting([up, fell]) == [up, None] and trained.meeting(None) is None
    banded = trained.schedules(flat, [up, up], None, "walker", 0.01)
    assert banded[0]["dead_band"] == pytest.approx(0.01)
    each = trained.schedules(flat, [up, up], None, "walker", [0.01, 0.02])  # one per gait
    assert [float(x["dead_band"]) for x in each] == pytest.approx([0.01, 0.02])
    with pytest.raises(ValueError, match="one dead band for all gaits or one per gait"):
        trained.schedules(flat, [up, up], None, "walker", [0.01])
    mixed = trained.schedules(flat, [up, None], [None, down], "walker")
    np.testing.assert_array_equal(mixed[0]["up"]["weights"], np.full((2, 8), 2.0))
    np.testing.assert_array_equal(mixed[1]["up"]["weights"], flat[1]["weights"])
    np.testing.assert_array_equal(mixed[0]["down"]["weights"], flat[0]["weights"])
    np.testing.assert_array_equal(mixed[1]["down"]["weights"], np.full((2, 8), 5.0))
    w = tmp_path / "flat"
    w.mkdir()
    np.savez(w / "best_params.npz", **flat[0])
    (w / "result.json").write_text(json.dumps({"env": "walker"}))
    with pytest.raises(ValueError, match="not a run of scripts/train_condition.py"):
        trained.meets_there(str(w))
    for flag in (["--meeting-specialists"], ["--dead-band", "1"], ["--dead-band", "nominal"],
                 ["--dead-band", "wide"], ["--dead-band", "nan"]):
        with pytest.raises(SystemExit) as e:
            script("robustness").main(["--env", "walker", "--feedback", "posture,placement",
                                       "--params", str(w)] + flag)
        assert e.value.code == 2


def test_dead_bands_in_degrees_or_from_the_nominal_model():
    """``trained.dead_bands``: degrees give every gait the same band in rad; "nominal"
    asks for gaits with balance gains before any episode runs."""
    gaits = [{"weights": np.zeros(3), "gains": np.zeros(2)}] * 3
    assert trained.dead_bands(1.5, "walker", "posture,lean", gaits) == [
        pytest.approx(np.deg2rad(1.5))] * 3
    assert trained.dead_bands(0.0, "walker", "posture,lean", gaits) == [0.0] * 3
    with pytest.raises(ValueError, match="balance terms"):
        trained.dead_bands("nominal", "walker", "posture,lean", [np.zeros(3)])


def test_nominal_dead_bands_cover_the_criterions_episodes():
    """``trained.nominal_dead_bands``: per gait, the largest slope estimate its closed
    loop reads on the nominal model over the criterion's starts (at rest and pushed),
    each start's episode as ``feedback.episode`` runs it."""
    from jaxdmp_envs import feedback
    from jaxdmp_envs import task as gait_tasks

    terms, t = "posture,placement,lean", 0.5
    r, p, loop = trained.gait("walker", terms, None, t)
    n_gains = len(loop.balance.gains)
    gaits = [dict(weights=np.asarray(p.x0, np.float32), gains=np.full(n_gains, g, np.float32))
             for g in (0.0, 0.2)]
    bands = trained.nominal_dead_bands("walker", terms, gaits, t)
    starts = np.asarray(gait_tasks.starts(p.push))
    assert len(starts) == 5 and len(bands) == 2
    trunk = robustness.body_id(p.env.mj_model, r.suite.trunk)
    each = jax.jit(jax.vmap(lambda w, vx: feedback.episode(
        p.env, p.env.sys, loop, w, p.cfg.n_steps, None, trunk, vx, estimates=True)[-1],
        in_axes=(None, 0)))
    for g, band in zip(gaits, bands, strict=True):
        slope = np.abs(np.asarray(each(jax.tree.map(jnp.asarray, g), jnp.asarray(starts))))
        assert 0 < band < 0.1
        np.testing.assert_allclose(band, slope.max(), rtol=1e-5)


def test_required_friction_reads_the_ground_force(tmp_path, script):
    """``jaxdmp_envs.friction``: the root's translational DoFs give the ground's force; its
    vertical part carries the robot's weight over an episode (vertical momentum), its
    tangential share stays inside each condition's friction cone, and the counted
    instants and shares follow their closed forms; ``scripts/friction_use.py`` reports it
    per gait."""
    from jaxdmp_envs import friction, quadruped
    from jaxdmp_envs import task as gait_tasks

    p = gait_tasks.plan_of(walker.ROBOT, t_max=2.0)
    env = p.env
    dofs, axes = friction.root_axes(env.mj_model)
    np.testing.assert_array_equal(dofs, [0, 1])
    np.testing.assert_array_equal(axes, [[1, 0, 0], [0, 0, 1]])
    q_env = gait_tasks.plan_of(quadruped.ROBOT, t_max=0.3).env
    dofs, axes = friction.root_axes(q_env.mj_model)
    np.testing.assert_array_equal(dofs, [0, 1, 2])
    np.testing.assert_array_equal(axes, np.eye(3))
    fixed = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><body><joint type='hinge'/><geom size='0.1'/></body>"
        "</worldbody></mujoco>")
    with pytest.raises(ValueError, match="no slide or free joint"):
        friction.root_axes(fixed)
    # closed forms: |F_t| / F_n where one foot bears at least a quarter of the weight
    force = jnp.asarray([[3.0, 0.0, 10.0], [3.0, 4.0, 10.0], [1.0, 0.0, 2.0],
                         [6.0, 0.0, 10.0], [1.0, 0.0, 10.0]])
    contact = jnp.asarray([[True, False], [False, True], [True, False], [True, True],
                           [True, False]])
    fallen = jnp.asarray([0.0, 0.0, 0.0, 0.0, 1.0])
    ratio, single = friction.required(force, contact, fallen, 20.0)
    np.testing.assert_array_equal(single, [True, True, False, False, False])
    np.testing.assert_allclose(np.asarray(ratio)[:2], [0.3, 0.5])
    assert float(friction.share_above(ratio, single, 0.4)) == 0.5
    assert float(friction.share_above(ratio, jnp.zeros(5, bool), 0.4)) == 0.0

    # a walk's ground force: on average the robot's weight, inside the friction cone
    targets = p.targets(jnp.asarray(walker.hand_tuned_weights()))
    ep, (f, on_ground) = jax.jit(lambda q: robustness.episode(
        env, env.sys, q, robustness.nominal(env.mj_model), 1, record=friction.recorder(env)))(
            targets)
    assert not np.asarray(env.record(ep).fallen).any()
    weight = friction.weight_n(env.mj_model)
    assert np.mean(np.asarray(f)[:, 2]) / weight == pytest.approx(1.0, abs=0.05)
    ratio, single = friction.required(f, on_ground, env.record(ep).fallen, weight)
    assert int(np.sum(single)) > 50 and float(np.max(np.where(single, ratio, 0.0))) <= 1.0 + 1e-3
    out, w = tmp_path / "fu.json", tmp_path / "w.npy"
    np.save(w, walker.hand_tuned_weights())
    assert script("friction_use").main(["--env", "walker", "--params", str(w), "--condition",
                                        "mu 0.5", "--t-max", "1.0", "--out", str(out)]) == 0
    r = json.loads(out.read_text())
    g = r["gaits"][0]
    assert r["condition"] == "mu 0.5" and g["instants"] > 20
    assert g["p50"] <= g["p95"] <= g["p99"] <= g["max"] <= 0.5 + 1e-3  # the cone at mu 0.5
    assert set(g["above"]) == {"0.5", "0.75"} and g["above"]["0.75"] == 0.0
    for bad in (["--condition", "mu 9"], ["--start-speed", "inf"]):
        with pytest.raises(SystemExit) as e:
            script("friction_use").main(["--env", "walker", "--params", str(w), "--out",
                                         str(out), *bad])
        assert e.value.code == 2
