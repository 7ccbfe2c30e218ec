/* Path classes and the path signature (pmc/constants.h: PATH_CLASS_*, PATH_SIG_*), in one place for
 * every kernel: the eye tracer (integrators/camera_path.h), the light tracer of the caustics pool
 * (pmc/light_seed.cl) and the seed kernel's balance weights (pmc/seed.cl). */
#ifndef PYRENDER_PMC_PMC_PATH_CLASS_H
#define PYRENDER_PMC_PMC_PATH_CLASS_H

#include "pmc/constants.h"

/* The class of a complete path from its signature: `interior_nonspec` non-specular vertices among
 * x1..x_{n-2} (n_interior of them), whether x1 and x2 are specular (x2 only meaningful when it is
 * interior). */
inline int path_class_of(int interior_nonspec, int n_interior, int v1_spec, int v2_spec) {
    if (interior_nonspec == 0) return PATH_CLASS_EMITTER;
    if (v1_spec) return PATH_CLASS_GLASS;
    if (n_interior == 1) return PATH_CLASS_DIRECT;
    return v2_spec ? PATH_CLASS_CAUSTIC : PATH_CLASS_DIFFUSE;
}

/* 1: the path of n vertices (camera and light included) is in the caustic class 𝒞, the paths the
 * caustics pool's light tracer produces: n >= CAUSTIC_MIN_VERTICES, x1 non-specular, >= 1 specular
 * vertex among x1..x_{n-2}, no interior vertex on a light */
inline int in_caustic_class(int n, int v1_spec, int n_spec, int interior_emitter) {
    return n >= CAUSTIC_MIN_VERTICES && !v1_spec && n_spec >= 1 && !interior_emitter;
}

/* the signature (PATH_SIG_*) of a path of n vertices: its length, the fields in_caustic_class reads and
 * its verdict (PATH_SIG_CAUSTIC_CLASS), so that no other code — the host's included — repeats the test */
inline int path_signature(int n, int v1_spec, int n_spec, int interior_emitter) {
    return min(n, PATH_SIG_N_MASK) | (v1_spec ? PATH_SIG_V1_SPEC : 0) |
           (min(n_spec, PATH_SIG_NSPEC_MASK) << PATH_SIG_NSPEC_SHIFT) |
           (interior_emitter ? PATH_SIG_INTERIOR_EMITTER : 0) |
           (in_caustic_class(n, v1_spec, n_spec, interior_emitter) ? PATH_SIG_CAUSTIC_CLASS : 0);
}

/* membership in 𝒞 of a path given by its signature */
inline int sig_in_caustic_class(int sig) {
    return (sig & PATH_SIG_CAUSTIC_CLASS) != 0;
}

#endif
