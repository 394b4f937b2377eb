"""Host calls from compiled programs (narutojax.host_call): the FFI target against io_callback, under
cond, scan and vmap, errors, and that JAX's persistent cache keeps such programs."""

import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from narutojax import host_call

pytestmark = pytest.mark.skipif(not host_call.available(), reason="the native host-call extension is not built")

SPEC = (jax.ShapeDtypeStruct((3,), jnp.float32), jax.ShapeDtypeStruct((), jnp.bool_))


def _program(channel, seen):
    """A scan whose body calls the host in a cond branch: x -> 2 x + 1 and whether x sums above 10."""

    def fn(x, t):
        seen.append((x.copy(), int(t)))
        return (2 * x + 1).astype(np.float32), np.asarray(x.sum() > 10)

    def run(x, handle):
        def body(x, t):
            y, big = jax.lax.cond(t % 2 == 0, lambda: host_call.host_call(channel, handle, "double", fn, SPEC, x, t), lambda: (x, jnp.bool_(False)))
            return y - 0.5, (y, big)

        return jax.lax.scan(body, x, jnp.arange(5, dtype=jnp.int32))

    return run


def test_the_ffi_call_gives_what_io_callback_gives():
    channel = host_call.HostChannel()
    seen_ffi, seen_cb = [], []
    x = jnp.asarray([1.0, 2.0, 3.0], jnp.float32)
    ffi = jax.jit(_program(channel, seen_ffi))(x, channel.handle_array())
    callback = jax.jit(lambda x: _program(None, seen_cb)(x, None))(x)
    # the slow, obvious reference: the same recurrence in numpy
    ref_x, ref_ys = np.array([1.0, 2.0, 3.0], np.float32), []
    for t in range(5):
        y = (2 * ref_x + 1) if t % 2 == 0 else ref_x
        ref_ys.append(y)
        ref_x = (y - 0.5).astype(np.float32)
    for a, b in zip(jax.tree_util.tree_leaves(ffi), jax.tree_util.tree_leaves(callback)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    np.testing.assert_array_equal(np.asarray(ffi[1][0]), np.stack(ref_ys))
    assert [t for _, t in seen_ffi] == [0, 2, 4] == [t for _, t in seen_cb]  # once per taken branch, never repeated
    assert list(np.asarray(ffi[1][1])) == [False, False, True, False, True]


def test_vmap_calls_the_host_once_per_element_and_channels_stay_apart():
    first, second = host_call.HostChannel(), host_call.HostChannel()
    calls = {1.0: [], 3.0: []}

    def make(tag):
        def fn(x):
            calls[tag].append(x.copy())
            return np.asarray(x * tag, np.float32), np.asarray(tag > 1)

        return fn

    def call(channel, tag):
        return lambda x, h: host_call.host_call(channel, h, "scale", make(tag), SPEC, x)

    xs = jnp.arange(6, dtype=jnp.float32).reshape(2, 3)
    out1 = jax.jit(jax.vmap(call(first, 1.0), in_axes=(0, None)))(xs, first.handle_array())
    out2 = jax.jit(jax.vmap(call(second, 3.0), in_axes=(0, None)))(xs, second.handle_array())
    np.testing.assert_array_equal(np.asarray(out1[0]), np.asarray(xs))
    np.testing.assert_array_equal(np.asarray(out2[0]), 3 * np.asarray(xs))
    assert list(np.asarray(out2[1])) == [True, True] and list(np.asarray(out1[1])) == [False, False]
    for tag in (1.0, 3.0):  # one call per batch element, each with its own row
        np.testing.assert_array_equal(np.stack(calls[tag]), np.asarray(xs))


def test_an_exception_on_the_host_reaches_the_caller_with_its_message():
    channel = host_call.HostChannel()

    def broken(x):
        raise ValueError("the simulator could not render pose 7")

    f = jax.jit(lambda x, h: host_call.host_call(channel, h, "broken", broken, SPEC[:1], x)[0])
    with pytest.raises(Exception, match="could not render pose 7"):
        np.asarray(f(jnp.zeros(3, jnp.float32), channel.handle_array()))

    def wrong_shape(x):
        return (np.zeros(4, np.float32),)

    g = jax.jit(lambda x, h: host_call.host_call(channel, h, "wrong", wrong_shape, SPEC[:1], x)[0])
    with pytest.raises(Exception, match=r"shape \(4,\), expected \(3,\)"):
        np.asarray(g(jnp.zeros(3, jnp.float32), channel.handle_array()))


@pytest.mark.slow
def test_a_program_that_calls_the_host_is_written_to_the_persistent_cache(tmp_path):
    # io_callback programs are refused by JAX's cache; the FFI host call's program is written, and a
    # second process with another handle loads it and gets its own channel's values
    script = textwrap.dedent(
        """
        import sys, jax, jax.numpy as jnp, numpy as np
        from narutojax import host_call
        from jax.experimental import io_callback
        for _ in range(int(sys.argv[1])):
            host_call.HostChannel()  # another handle in each process
        channel = host_call.HostChannel()
        spec = (jax.ShapeDtypeStruct((2,), jnp.float32),)
        tag = float(channel.handle)

        def with_ffi(x, h):
            return host_call.host_call(channel, h, "tag", lambda a: (a + tag,), spec, x)[0] * 3

        def with_callback(x):
            return io_callback(lambda a: (a + tag).astype(np.float32), spec[0], x, ordered=False) * 5

        print(np.asarray(jax.jit(with_ffi)(jnp.ones(2, jnp.float32), channel.handle_array())).tolist(), channel.handle)
        jax.jit(with_callback)(jnp.ones(2, jnp.float32)).block_until_ready()
        """
    )
    env = {**os.environ, "JAX_COMPILATION_CACHE_DIR": str(tmp_path / "cache"), "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0", "JAX_EXPLAIN_CACHE_MISSES": "1"}
    outputs = [subprocess.run([sys.executable, "-c", script, str(n)], env=env, capture_output=True, text=True, timeout=120) for n in (0, 4)]
    for out in outputs:
        assert out.returncode == 0, out.stderr[-2000:]
    entries = sorted(p.name for p in (tmp_path / "cache").iterdir())
    assert sum(name.startswith("jit_with_ffi-") for name in entries) == 1, entries
    assert not any(name.startswith("jit_with_callback-") for name in entries), entries
    missed = ["CACHE MISS for 'jit_with_ffi'" in out.stderr for out in outputs]
    assert missed == [True, False], missed  # compiled by the first process, loaded by the second
    results = [out.stdout.strip().splitlines()[-1].rsplit(" ", 1) for out in outputs]
    handles = [int(handle) for _, handle in results]
    assert handles[0] != handles[1]
    for (values, _), handle in zip(results, handles):
        assert values == str([3.0 * (1 + handle)] * 2), (values, handle)
