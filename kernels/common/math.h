/* Small vector helpers shared by all kernels. */
#ifndef PYRENDER_PMC_MATH_H
#define PYRENDER_PMC_MATH_H

#define PI_F      3.14159265358979323846f
#define INV_PI_F  0.31830988618379067154f
#define INV_2PI_F 0.15915494309189533577f
#define FLT_BIG   3.0e38f

inline float3 f3(float4 v) { return v.xyz; }
inline float4 f4(float3 v, float w) { return (float4)(v, w); }

inline float luminance(float3 c) { return 0.212671f * c.x + 0.715160f * c.y + 0.072169f * c.z; }
inline float max3(float3 c) { return fmax(c.x, fmax(c.y, c.z)); }
inline float safe_sqrt(float x) { return sqrt(fmax(x, 0.0f)); }
inline float sqr(float x) { return x * x; }

/* Orthonormal basis around unit n (Duff et al. 2017, "Building an orthonormal basis, revisited"). */
inline void make_basis(float3 n, float3 *t, float3 *b) {
    float s = n.z >= 0.0f ? 1.0f : -1.0f;
    float a = -1.0f / (s + n.z);
    float bb = n.x * n.y * a;
    *t = (float3)(1.0f + s * n.x * n.x * a, s * bb, -s * n.x);
    *b = (float3)(bb, s + n.y * n.y * a, -n.y);
}

inline float3 to_world(float3 v, float3 n, float3 t, float3 b) { return v.x * t + v.y * b + v.z * n; }
inline float3 to_local(float3 v, float3 n, float3 t, float3 b) { return (float3)(dot(v, t), dot(v, b), dot(v, n)); }

inline bool all_finite3(float3 v) { return isfinite(v.x) && isfinite(v.y) && isfinite(v.z); }

#endif
