"""Tasks by name: the built-in toy, installed entry points, registered factories."""

import functools

import pytest

from jaxdmp import tasks


def test_installed_entry_points_and_the_toy_are_known():
    installed = tasks._installed()
    assert installed["walker"] == "jaxdmp_envs.walker:make_task"
    assert {"walker", "walker_report", "quadruped", "quadruped_full", "toy"} <= set(tasks.names())
    assert tasks.source_packages()[:2] == ("jaxdmp", "jaxdmp_envs")


def test_a_registered_task_is_made_and_its_package_is_in_the_digest(monkeypatch):
    monkeypatch.setattr(tasks, "_REGISTRY", dict(tasks._REGISTRY))
    tasks.register("toy_short", functools.partial(tasks.toy_task, horizon=0.5))
    assert "toy_short" in tasks.names()
    t = tasks.make("toy_short")
    assert t.name == "toy" and "100 RK4 steps" in t.describe
    tasks.register("by_path", "jaxdmp.tasks:toy_task")
    assert tasks.make("by_path", init="random").x0.shape == (1, 20)
    with pytest.raises(ValueError, match="unknown env 'moon'; known: by_path, quadruped"):
        tasks.make("moon")
