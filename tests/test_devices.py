"""One CPU device per core, batches split over devices, and the CPU speed-ups' switch."""

import jax
import jax.numpy as jnp
import numpy as np

from jaxdmp.cpu import devices, speedups


def test_request_sets_the_count_once_and_the_users_choice_wins(monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_foo=1")
    assert devices.request_cpu_devices(3)
    assert "--xla_force_host_platform_device_count=3" in devices.os.environ["XLA_FLAGS"]
    assert "--xla_cpu_foo=1" in devices.os.environ["XLA_FLAGS"]
    assert not devices.request_cpu_devices(5)  # already set: kept
    assert devices.os.environ["XLA_FLAGS"].count("device_count") == 1
    monkeypatch.setenv("XLA_FLAGS", "")
    assert not devices.request_cpu_devices(1)  # one device: nothing to ask for
    assert devices.cpu_cores() >= 1


def test_shard_batch_splits_the_batch_axis_and_replicates_the_rest():
    n = jax.device_count()
    tree = {"w": jnp.arange(4.0 * n).reshape(2 * n, 2), "tau": jnp.asarray(1.0)}
    out = devices.shard_batch(tree)
    np.testing.assert_array_equal(out["w"], tree["w"])
    assert len(out["w"].sharding.device_set) == n
    assert out["w"].addressable_shards[0].data.shape == (2, 2)
    assert out["tau"].sharding.is_fully_replicated


def test_small_loop_option_merges_with_the_users_flags_and_theirs_wins(monkeypatch):
    monkeypatch.setattr(speedups, "_backends_started", lambda: False)
    option = "xla_cpu_small_while_loop_byte_threshold"
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_foo=1")
    assert speedups._small_loops(5000) is None
    assert devices.os.environ["XLA_FLAGS"] == (
        f"--xla_cpu_foo=1 --xla_backend_extra_options={option}=5000")
    assert "user's value is kept" in speedups._small_loops(5000)  # already set: kept
    monkeypatch.setenv("XLA_FLAGS", "--xla_backend_extra_options=a=1 --xla_cpu_foo=1")
    assert speedups._small_loops(speedups.SMALL_LOOP_BYTES) is None
    assert devices.os.environ["XLA_FLAGS"] == (
        f"--xla_backend_extra_options=a=1,{option}={speedups.SMALL_LOOP_BYTES} "
        "--xla_cpu_foo=1")
    monkeypatch.setenv("XLA_FLAGS", f"--xla_backend_extra_options={option}=1024")
    assert speedups._small_loops(5000) is not None  # the user's value wins
    assert devices.os.environ["XLA_FLAGS"].endswith("=1024")


def test_small_loop_option_is_not_set_once_the_backends_run(monkeypatch):
    jax.devices()  # started
    monkeypatch.setenv("XLA_FLAGS", "")
    assert "backends have started" in speedups._small_loops(5000)
    assert devices.os.environ["XLA_FLAGS"] == ""
