"""Counter-based random numbers and keyed permutations, for engines that must repeat bit for
bit in parallel (docs/beyond-maxwellian.md, the DSMC engine).

Nothing here has state: a random number is a hash of its key, ``(seed, window, cell, test)``,
so any thread can draw the numbers of any test in any order and get the same ones.

* :func:`mix64` is the finaliser of splitmix64 (Steele, Lea & Flood 2014), a bijection of the
  64-bit integers whose outputs for consecutive inputs pass BigCrush; :func:`key` chains it
  over the parts of a key, :func:`uniform` turns a hash into a double in [0, 1).
* :func:`permute` is a keyed bijection of [0, n): a Feistel network (Luby & Rackoff) on the
  smallest power of two >= n, split into halves of b - b // 2 and b // 2 bits, each round
  adding a 32-bit hash of one half and the round key to the other, walked along its cycle
  until it lands below n (Black & Rogaway's cycle walking, under two steps on average). The
  DSMC engine deals its spheres into cells with it, afresh at every window, so that the
  spheres sharing a cell in one window are spread over all cells in the next, as a uniformly
  random dealing would spread them (molecular chaos). Structured dealings (fixed XOR masks,
  offsets) keep groups together: see tests/test_dsmc.py.

``mix64_numpy`` computes the same integers as :func:`mix64` in Python, for tests.
"""


import numpy as np
import taichi as ti

GOLDEN = 0x9E3779B97F4A7C15  # 2^64 / golden ratio, splitmix64's increment
MASK64 = (1 << 64) - 1
MAX_FEISTEL_ROUNDS = 12


def feistel_rounds(n: int) -> int:
    """Rounds of the Feistel network on the domain of n: four where its halves have 8 bits or
    more, more on small domains, whose halves are too short for four rounds to mix (measured:
    the pair frequencies of 20 000 matchings of 16 spheres are off by 100 standard deviations
    with four rounds, within one with eight; 8 spheres need twelve)."""
    bits = sum(domain_bits(n))
    return 4 if bits >= 16 else 8 if bits >= 5 else 12


@ti.func
def mix64(z):
    """splitmix64's finaliser of a u64."""
    z = (z ^ (z >> ti.u64(30))) * ti.u64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> ti.u64(27))) * ti.u64(0x94D049BB133111EB)
    return z ^ (z >> ti.u64(31))


@ti.func
def key(a, b):
    """The hash of the pair (a, b) of u64: mix64(mix64(a + golden) ^ b)... chained so that
    keys of different parts do not collide."""
    return mix64(mix64(a + ti.u64(GOLDEN)) ^ (b * ti.u64(GOLDEN) + ti.u64(0x632BE59BD9B4E019)))


@ti.func
def uniform(h):
    """A double in [0, 1) from the top 53 bits of a hash (converted as a signed integer, exact
    below 2^53 and one instruction on x86-64, where an unsigned 64-bit one is a dozen)."""
    return ti.cast(ti.cast(h >> ti.u64(11), ti.i64), ti.f64) * (1.0 / 9007199254740992.0)


@ti.func
def half_hash(x, k):
    """The Feistel round function: a 32-bit hash of half ``x`` (u32) under round key ``k`` (u32)."""
    z = (x ^ k) * ti.u32(0x9E3779B1)
    z ^= z >> ti.u32(15)
    z *= ti.u32(0x85EBCA77)
    z ^= z >> ti.u32(13)
    z *= ti.u32(0xC2B2AE3D)
    return z ^ (z >> ti.u32(16))


@ti.func
def feistel(x, k, rounds, low_bits, high_bits):
    """``rounds`` Feistel rounds on x < 2^(low_bits + high_bits) (u32), keys k[t] (u32)."""
    low_mask = (ti.u32(1) << ti.cast(low_bits, ti.u32)) - ti.u32(1)
    high_mask = (ti.u32(1) << ti.cast(high_bits, ti.u32)) - ti.u32(1)
    hi = x >> ti.cast(low_bits, ti.u32)
    lo = x & low_mask
    for t in ti.static(range(MAX_FEISTEL_ROUNDS)):
        if t < rounds:
            if ti.static(t % 2 == 0):
                hi = (hi + half_hash(lo, k[t])) & high_mask
            else:
                lo = (lo + half_hash(hi, k[t])) & low_mask
    return (hi << ti.cast(low_bits, ti.u32)) | lo


@ti.func
def feistel_keys(seed, index):
    """The u32 Feistel keys (MAX_FEISTEL_ROUNDS of them) of permutation ``index`` under
    ``seed`` (both u64)."""
    base = key(seed, index)
    k = ti.Vector.zero(ti.u32, MAX_FEISTEL_ROUNDS)
    for t in ti.static(range(0, MAX_FEISTEL_ROUNDS, 2)):
        a = mix64(base + ti.u64(1 + t // 2))
        k[t] = ti.cast(a & ti.u64(0xFFFFFFFF), ti.u32)
        k[t + 1] = ti.cast(a >> ti.u64(32), ti.u32)
    return k


@ti.func
def permute(x, n, k, rounds, low_bits, high_bits):
    """The keyed bijection of [0, n) (cycle-walking Feistel); x < n, as i32."""
    y = feistel(ti.cast(x, ti.u32), k, rounds, low_bits, high_bits)
    while y >= ti.cast(n, ti.u32):
        y = feistel(y, k, rounds, low_bits, high_bits)
    return ti.cast(y, ti.i32)


def domain_bits(n: int) -> tuple[int, int]:
    """(low, high) half widths of the Feistel domain 2^(low + high) >= n, both at least 1."""
    bits = max(2, (n - 1).bit_length())
    return bits - bits // 2, bits // 2


@ti.kernel
def _permutations(seed: ti.u64, first: ti.i64, n: ti.i32, rounds: ti.i32, low_bits: ti.i32,
                  high_bits: ti.i32, out: ti.types.ndarray(dtype=ti.i32, ndim=2)):
    for r, x in ti.ndrange(out.shape[0], out.shape[1]):
        k = feistel_keys(seed, ti.cast(first + r, ti.u64))
        out[r, x] = permute(x, n, k, rounds, low_bits, high_bits)


def permutations(seed: int, first: int, count: int, n: int) -> np.ndarray:
    """Permutations first, first + 1, ... of [0, n) under ``seed``, as the rows of an array
    (count, n): row r maps x to out[r, x] (tests)."""
    out = ti.ndarray(ti.i32, shape=(count, n))
    _permutations(seed & MASK64, first, n, feistel_rounds(n), *domain_bits(n), out)
    return out.to_numpy()


def mix64_numpy(z: int) -> int:
    """NumPy-free twin of :func:`mix64` on a Python int."""
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK64
    return z ^ (z >> 31)
