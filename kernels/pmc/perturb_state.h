/* What a perturbation keeps about the current path between its proposals (pmc/perturbations.h). */
#ifndef PYRENDER_PMC_PERTURB_STATE_H
#define PYRENDER_PMC_PERTURB_STATE_H

#include "pmc/target.h"

typedef struct {
    int kind;         /* PERTURB_* chosen by the path's form (0: none can move it) */
    int index;        /* the perturbation's anchor vertex (Veach lens: l; caustics: j1; new lens: h, see perturb_lens_new.h) */
    int changed;      /* an accepted proposal replaces vertices 0 .. changed-1 of the path */
    float aux;        /* a perturbation-specific scalar of the current path (caustics: angle scale) */
    float3 suffix;    /* colour of the vertices no proposal of this perturbation changes */
    PathValue vx;     /* target value of the current path (the factors that change) */
} PerturbState;

#endif
