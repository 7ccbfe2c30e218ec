/* Layout self-test: for every entry of LAYOUT_STRUCTS write sizeof, for every entry of
 * LAYOUT_FIELDS write offsetof, in list order. pyrender_pmc/layout.py compares with numpy. */
#include "common/types.h"

#define OFFSETOF(S, f) ((int)((size_t)&(((S *)0)->f)))
#define WRITE_SIZE(S) out[i++] = (int)sizeof(S);
#define WRITE_OFFSET(S, f) out[i++] = OFFSETOF(S, f);

__kernel void layout_probe(__global int *out) {
    if (get_global_id(0) != 0) return;
    int i = 0;
    LAYOUT_STRUCTS(WRITE_SIZE)
    LAYOUT_FIELDS(WRITE_OFFSET)
    out[i] = -12345;  /* end marker */
}
