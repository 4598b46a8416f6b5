"""One CPU device per core, and batches split over devices."""

import jax
import jax.numpy as jnp
import numpy as np

from jaxdmp import devices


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
