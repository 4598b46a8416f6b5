"""Tasks by name: the built-in toy, installed entry points, registered factories."""

import functools

import pytest

from jaxdmp import tasks
from jaxdmp.tasks import registry, toy


def test_installed_entry_points_and_the_toy_are_known():
    installed = registry._installed()
    assert installed["walker"] == "jaxdmp_envs.walker:make_task"
    assert {"walker", "walker_report", "quadruped", "quadruped_full", "toy"} <= set(tasks.names())
    assert tasks.source_packages()[:2] == ("jaxdmp", "jaxdmp_envs")


def test_a_registered_task_is_made_and_its_package_is_in_the_digest(monkeypatch):
    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))
    tasks.register("toy_short", functools.partial(toy.make_task, horizon=0.5))
    assert "toy_short" in tasks.names()
    t = tasks.make("toy_short")
    assert t.name == "toy" and "100 RK4 steps" in t.describe
    tasks.register("by_path", "jaxdmp.tasks.toy:make_task")
    assert tasks.make("by_path", init="random").x0.shape == (1, 20)
    with pytest.raises(ValueError, match="unknown env 'moon'; known: by_path, dog, quadruped"):
        tasks.make("moon")


def test_a_task_declares_its_options_and_the_rest_are_refused_by_name():
    assert tasks.options("toy") == ("horizon", "dt", "init", "key")
    assert set(tasks.options("walker")) >= {"init", "physics", "feedback", "randomize"}
    with pytest.raises(TypeError, match="task 'toy' takes no option 'physics'; its options: "
                                        "horizon, dt, init, key"):
        tasks.make("toy", physics="native")
    t = tasks.make("toy")
    assert t.cache_key == ("toy", 2.0, 5e-3, "imitation")
    assert t.cost.keyed is False and t.cost.host is None  # a plain function: one vmap
