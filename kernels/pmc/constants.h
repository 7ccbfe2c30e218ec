/* Named constants shared by the PMC kernels and the Python driver.
 *
 * pyrender_pmc/integrators/pmc/constants.py reads this file (every `#define NAME value` line), so
 * the host never repeats a literal: add a constant here and it exists on both sides.
 */
#ifndef PYRENDER_PMC_PMC_CONSTANTS_H
#define PYRENDER_PMC_PMC_CONSTANTS_H

/* ---- perturbations (bit values: the `enabled` mask of pmc_mutate) ----------------------------- */
#define PERTURB_NONE          0
#define PERTURB_LENS_VEACH    1   /* Veach's lens perturbation, paths E S* D (D|L)            */
#define PERTURB_CAUSTIC_VEACH 2   /* Veach's caustics perturbation, paths E D S+ (D|L)        */
#define PERTURB_LENS_NEW      4   /* the paper's new lens perturbation, every path form       */
#define PERTURB_COUNT_SLOTS   8   /* size of per-perturbation statistics tables (max bit + 1) */

/* ---- path classes, by the S/D signature of x1 .. x_{n-2} (x_{n-1} is the light) ---------------
 * Disjoint; every perturbation keeps the signature, so a chain never leaves its class. */
#define PATH_CLASS_EMITTER  1   /* E S* L: an emitter seen directly or through specular chains  */
#define PATH_CLASS_DIRECT   2   /* E D L: direct illumination of the first visible surface       */
#define PATH_CLASS_DIFFUSE  4   /* E D D ...: x1 and x2 non-specular (the rest of the non-caustic) */
#define PATH_CLASS_CAUSTIC  8   /* E D S+ ...: x1 non-specular, x2 specular                     */
#define PATH_CLASS_GLASS    16  /* E S+ D ...: x1 specular, some later vertex non-specular       */
#define PATH_CLASS_ALL      31

/* ---- path signature (the seed kernel's sig_out): decides membership of the caustic class 𝒞 ------
 * bits 0-7: vertex count n; bit 8: x1 specular; bits 9-15: specular vertices among x1..x_{n-2};
 * bit 16: an interior vertex lies on a light. 𝒞 (the paths the caustics pool's light tracer produces):
 * n >= CAUSTIC_MIN_VERTICES, x1 non-specular, >= 1 specular vertex, no interior emitter. The one test
 * in the kernels is in_caustic_class() of kernels/pmc/path_class.h (path_signature() packs the bits);
 * pools/caustics.py in_caustic_class reads these fields on the host. The paper: "the length of the path
 * must be over 4 vertices"; the other two conditions already imply n >= 4 (E D S L), and the strict
 * reading n > 4 would drop the simplest caustic, a mirror's E D S L, so 4 vertices count. */
#define CAUSTIC_MIN_VERTICES      4
#define PATH_SIG_N_MASK           255     /* bits 0-7, after no shift                         */
#define PATH_SIG_V1_SPEC          256     /* bit 8                                            */
#define PATH_SIG_NSPEC_SHIFT      9
#define PATH_SIG_NSPEC_MASK       127     /* bits 9-15, after the shift (counts saturate here) */
#define PATH_SIG_INTERIOR_EMITTER 65536   /* bit 16                                           */
#define PATH_SIG_CAUSTIC_CLASS    131072  /* bit 17: the path is in the caustic class (in_caustic_class of
                                             pmc/path_class.h, set by path_signature; the host reads it) */

/* ---- seed kernel modes ---------------------------------------------------------------------- */
#define SEED_MODE_ENERGY 0   /* trace, splat the pt classes, track, report W and f; no path kept */
#define SEED_MODE_RECORD 1   /* re-trace the same path (same random numbers) and store it in a slot */

/* ---- pools (PathHeader.pool) ------------------------------------------------------------------ */
#define POOL_PIXEL    0   /* pixel positions: stratified and perceptual-variance (pixel_pool) */
#define POOL_CAUSTICS 1   /* caustics paths traced from the lights (caustic_pool)            */

#endif
