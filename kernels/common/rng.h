/* Counter-based random numbers: Philox4x32-10 (Salmon et al. 2011, "Parallel random numbers:
 * as easy as 1, 2, 3"), written from the paper's description.
 *
 * A stream is a pure function of (seed, purpose, path id, step): the key is (seed, purpose), the
 * counter is (path id low, path id high, step, block). Nothing depends on the buffer slot or the
 * launch order, so every run is reproducible from its seed, on any device. `purpose` separates
 * independent uses (camera sampling, BSDF, light sampling, Russian roulette, mutations, ...), `path
 * id` is a globally unique id of the path (e.g. pixel + npix * sample index), `step` the bounce or
 * mutation number. Each call of rng_next() yields four fresh uniform floats in [0, 1).
 */
#ifndef PYRENDER_PMC_RNG_H
#define PYRENDER_PMC_RNG_H

#define RNG_PURPOSE_CAMERA   1u
#define RNG_PURPOSE_BSDF     2u
#define RNG_PURPOSE_LIGHT    3u
#define RNG_PURPOSE_RR       4u
#define RNG_PURPOSE_SEED     5u   /* PMC seed-candidate choice */
#define RNG_PURPOSE_MUTATE   6u   /* PMC mutations: key = chain id, step = mutation index */
#define RNG_PURPOSE_TEST     99u

typedef struct {
    uint4 ctr;
    uint2 key;
} Rng;

/* The 32x32 -> 64-bit products are written as ulong multiplies: PoCL's mul_hi(uint, uint) is a slow
 * portable routine (16-bit limbs), and scalar state avoids rebuilding a uint4 every round; both give
 * bitwise the same numbers (known-answer tests in tests/test_rng.py), 6x faster per block. */
inline uint4 philox4x32_10(uint4 c, uint2 k) {
    const uint M0 = 0xD2511F53u, M1 = 0xCD9E8D57u;
    const uint W0 = 0x9E3779B9u, W1 = 0xBB67AE85u;
    uint c0 = c.x, c1 = c.y, c2 = c.z, c3 = c.w, k0 = k.x, k1 = k.y;
    for (int r = 0; r < 10; ++r) {
        ulong p0 = (ulong)M0 * (ulong)c0;
        ulong p1 = (ulong)M1 * (ulong)c2;
        uint n0 = (uint)(p1 >> 32) ^ c1 ^ k0;
        uint n2 = (uint)(p0 >> 32) ^ c3 ^ k1;
        c1 = (uint)p1; c3 = (uint)p0; c0 = n0; c2 = n2;
        k0 += W0;
        k1 += W1;
    }
    return (uint4)(c0, c1, c2, c3);
}

/* uniform float in [0, 1) from the top 24 bits */
inline float u32_to_unit(uint x) { return (float)(x >> 8) * (1.0f / 16777216.0f); }

inline Rng rng_init(uint seed, uint purpose, ulong path_id, uint step) {
    Rng r;
    r.key = (uint2)(seed, purpose);
    r.ctr = (uint4)((uint)(path_id & 0xffffffffUL), (uint)(path_id >> 32), step, 0u);
    return r;
}

inline float4 rng_next4(Rng *r) {
    uint4 x = philox4x32_10(r->ctr, r->key);
    r->ctr.w += 1u;
    return (float4)(u32_to_unit(x.x), u32_to_unit(x.y), u32_to_unit(x.z), u32_to_unit(x.w));
}

inline uint4 rng_next_u4(Rng *r) {
    uint4 x = philox4x32_10(r->ctr, r->key);
    r->ctr.w += 1u;
    return x;
}

#endif
