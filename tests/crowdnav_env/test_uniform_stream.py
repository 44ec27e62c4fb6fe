"""UniformStream hands out the doubles of rng.random() in order and leaves the Generator where they do."""

from __future__ import annotations

import numpy as np
import pytest

from crowdnav_env.uniform_stream import UniformStream

BIT_GENERATORS = [np.random.PCG64, np.random.PCG64DXSM, np.random.MT19937, np.random.Philox, np.random.SFC64]


def same_state(a, b) -> bool:
    """Bit generator states (nested dicts of ints and arrays) equal in every entry."""
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(same_state(a[k], b[k]) for k in a)
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and a.dtype == b.dtype and np.array_equal(a, b)
    return a == b


def _generator(kind, seed: int, buffered_half: bool) -> np.random.Generator:
    rng = np.random.Generator(kind(seed))
    if buffered_half:  # a small-range integer leaves half of a 64-bit output buffered (PCG64: has_uint32)
        rng.integers(0, 7, dtype=np.int32)
    return rng


@pytest.mark.parametrize("kind", BIT_GENERATORS)
@pytest.mark.parametrize("buffered_half", [False, True])
def test_doubles_taken_and_generator_state_after_close_equal_one_random_call_per_take(kind, buffered_half):
    plan = np.random.default_rng(7)
    for seed in range(25):
        streamed, direct = _generator(kind, seed, buffered_half), _generator(kind, seed, buffered_half)
        stream = UniformStream(streamed)
        for _ in range(int(plan.integers(1, 12))):
            count = int(plan.integers(0, 400))
            ahead = int(plan.integers(0, 3000))
            shown = stream.window(count, ahead)
            assert shown.shape[0] >= count
            expected = direct.random(count)
            assert (shown[:count].view(np.uint64) == expected.view(np.uint64)).all()
            stream.take(count)
        stream.close()
        assert same_state(streamed.bit_generator.state, direct.bit_generator.state)
        assert streamed.random() == direct.random()  # and the stream goes on from there


def test_window_is_read_only_and_take_refuses_doubles_not_drawn():
    stream = UniformStream(np.random.default_rng(0))
    shown = stream.window(4)
    with pytest.raises(ValueError, match="read-only"):
        shown[0] = 0.5
    with pytest.raises(ValueError, match=r"can take 0 to 4 doubles .* got 5"):
        stream.take(5)


def test_close_is_idempotent_and_a_closed_stream_draws_nothing_more():
    rng, direct = np.random.default_rng(3), np.random.default_rng(3)
    stream = UniformStream(rng)
    stream.window(3, 100)
    stream.take(3)
    stream.close()
    stream.close()
    direct.random(3)
    assert same_state(rng.bit_generator.state, direct.bit_generator.state)
    with pytest.raises(RuntimeError, match="closed"):
        stream.window(500)
