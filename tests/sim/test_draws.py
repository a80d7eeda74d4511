"""``sim.draws``: numpy's PCG64 generator read from its raw words, checked against the
generator itself (its ziggurat tables, and the draws a sequence of calls makes)."""

from __future__ import annotations

import numpy as np

from jaxplace.sim import draws

MASK128 = (1 << 128) - 1


def test_ziggurat_tables_are_numpys():
    """Feed the generator one chosen word (a state whose next output is that word) and
    read back the normal it makes and whether it drew more words (off the fast path):
    ``WI`` is the value at ``rabs = 1``, ``KI`` the first ``rabs`` off the fast path."""
    bg = np.random.PCG64(0)
    g = np.random.Generator(bg)
    inc = bg.state["state"]["inc"]
    inverse = pow(draws.MULTIPLIER, -1, 1 << 128)

    def fast(idx: int, rabs: int) -> tuple[bool, float]:
        word = idx | (rabs << 9)  # sign bit 0; the state after one step is the word itself (output = low half)
        bg.state = {"bit_generator": "PCG64", "state": {"state": ((word - inc) * inverse) & MASK128, "inc": inc},
                    "has_uint32": 0, "uinteger": 0}  # fmt: skip
        x = g.standard_normal()
        return bg.state["state"]["state"] == word, x

    for idx in range(256):
        ki = int(draws.ZIGGURAT_KI[idx])
        if ki == 0:
            assert not fast(idx, 0)[0] and draws.ZIGGURAT_WI[idx] == 0
            continue
        on, x = fast(idx, 1)
        assert on and x == draws.ZIGGURAT_WI[idx]
        assert fast(idx, ki - 1)[0]
        assert ki == 1 << 52 or not fast(idx, ki)[0]


def test_words_give_the_generators_draws():
    """A mixed sequence of calls, emulated word by word: ``random()`` one word,
    ``integers(n)`` a 32-bit half (a held one first), ``integers(1)`` nothing,
    ``standard_normal`` one word on the fast path."""
    rng = np.random.default_rng(7)
    words = draws.Words(rng)
    words.grow(10)
    assert words.size >= 1 << 16
    p, held = 0, -1
    for step in range(3000):
        kind = step % 5
        if kind == 0:
            assert rng.random() == words.double[p]
            p += 1
        elif kind in (1, 2):
            n = (7, 1000, 1)[step % 3]
            got = int(rng.integers(n))
            if n == 1:
                assert got == 0
                continue
            if held >= 0:
                u, held = held, -1
            else:
                u, held, p = int(words.half[2 * p]), int(words.half[2 * p + 1]), p + 1
            assert ((u * n) & draws.MASK32) >= draws.rejection_threshold(n)  # no rejection in this stream
            assert got == draws.bounded(u, n)
        else:
            x = rng.standard_normal()
            if words.slow_before[p + 1] == words.slow_before[p]:
                assert x == words.normal(np.array([p]))[0]
                p += 1
            else:  # off the fast path: a positioned generator draws it and says where it ended
                g, s = words.generator_at(p)
                assert g.standard_normal() == x
                p, _ = words.position_after(g, p, s)
                assert p >= 2
    g, s = words.generator_at(p, held)
    assert g.random() == rng.random()
    assert int(g.integers(1000)) == int(rng.integers(1000))
    after = (p + 1, -1) if held >= 0 else (p + 2, int(words.half[2 * (p + 1) + 1]))  # the integer took a new word
    assert words.position_after(g, p, s) == after


def test_rejection_threshold():
    assert [draws.rejection_threshold(n) for n in (1, 2, 8, 16)] == [0, 0, 0, 0]
    assert draws.rejection_threshold(3) == (2**32 - 3) % 3 == 1
    assert draws.rejection_threshold(1000) == (2**32) % 1000
