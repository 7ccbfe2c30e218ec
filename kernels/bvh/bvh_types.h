/* BVH records shared with the host. Owned by the BVH code (pyrender_pmc/accel/bvh.py, which documents
 * the build); traversal is in bvh/traverse.h.
 *
 * Bvh4Node: a 4-wide node. Lane i of each float4 slab is child i's box, so one visit tests 4 boxes
 * with float4 arithmetic. The six slabs are contiguous and are also read as float4[6] indexed
 * 2*axis + (0: min, 1: max).
 *   child[i] >  0 : inner node index (the root, node 0, is nobody's child)
 *   child[i] <  0 : leaf, BvhTriPacket index -1 - child[i]
 *   child[i] == 0 : empty slot; its box is inverted (min = +inf, max = -inf) and never hit.
 *
 * BvhTriPacket: 4 triangles in SoA form, lane = triangle; p<v><axis> is coordinate <axis> of vertex v,
 * also read as float4[9] indexed 3*v + axis. prim[i] is the scene-order triangle index of lane i.
 * Packets with fewer than 4 triangles repeat their last triangle.
 */
#ifndef PYRENDER_PMC_BVH_TYPES_H
#define PYRENDER_PMC_BVH_TYPES_H

typedef struct {
    float4 min_x, max_x, min_y, max_y, min_z, max_z;
    int4   child;
    int4   pad0;  /* 128 bytes: a node is exactly two 64-byte cache lines */
} Bvh4Node;

typedef struct {
    float4 p0x, p0y, p0z;
    float4 p1x, p1y, p1z;
    float4 p2x, p2y, p2z;
    int4   prim;
} BvhTriPacket;   /* 160 bytes */

#define BVH_LAYOUT_FIELDS(X) \
    X(Bvh4Node, min_x) X(Bvh4Node, max_x) X(Bvh4Node, min_y) X(Bvh4Node, max_y) \
    X(Bvh4Node, min_z) X(Bvh4Node, max_z) X(Bvh4Node, child) \
    X(BvhTriPacket, p0x) X(BvhTriPacket, p0y) X(BvhTriPacket, p0z) \
    X(BvhTriPacket, p1x) X(BvhTriPacket, p1y) X(BvhTriPacket, p1z) \
    X(BvhTriPacket, p2x) X(BvhTriPacket, p2y) X(BvhTriPacket, p2z) X(BvhTriPacket, prim)
#define BVH_LAYOUT_STRUCTS(X) X(Bvh4Node) X(BvhTriPacket)

#endif
