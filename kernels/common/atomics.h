/* Float atomic add emulated with atomic_cmpxchg (OpenCL 1.2 core, no extension needed).
 * The order of concurrent adds is not fixed, so a splat film is reproducible from its seed up to
 * the order of float summation, not bitwise. */
#ifndef PYRENDER_PMC_ATOMICS_H
#define PYRENDER_PMC_ATOMICS_H

inline void atomic_add_float(volatile __global float *addr, float v) {
    union { uint u; float f; } old, next;
    do {
        old.f = *addr;
        next.f = old.f + v;
    } while (atomic_cmpxchg((volatile __global uint *)addr, old.u, next.u) != old.u);
}

#endif
