"""A numpy model of the PMC-ER-E driver's decision logic on a 1-D image (tests only).

The "scene" is a line of ``n_pix`` pixels with a target f(x) > 0 on [0, n_pix); a path is a point x, its
seed energy is W = f(x) / p(x) with x stratified in its pixel (p = 1), and a mutation is a symmetric random
walk (Metropolis, expected-value deposits into pixel bins). Only the bookkeeping is modelled — pools,
chain counts, slots, roulette, the end of the render — so a bias in that logic shows up quickly, with the
exact answer ∫_pixel f known.

``scheme="exact"`` mirrors pyrender_pmc/integrators/pmc/driver.py and its seed table (seed_table.py):
every chain of a seed starts at once (pending chains wait for free slots before the next seed), seeds
start in a fixed random order, a T cap pays the unreached seeds their energy at their own pixel, and the
render ends by draining.
``scheme="old"`` mirrors the driver before the restructure: a seed's chains run one after another in one
slot, elimination by the acceptance rule (continue probability up to 1), and at the end every live member
is paid (m + chains_left) e_d K / q at its current path.
"""
from __future__ import annotations

import math
from collections import deque

import numpy as np


def bump_target(n_pix=32, period=32):
    """1 + a bump of height 4 in the middle of every `period` pixels"""
    def f(x):
        return 1.0 + 4.0 * np.exp(-((np.mod(x, period) - 0.5 * period) / 2.0) ** 2)
    # exact pixel integrals by fine quadrature
    xs = (np.arange(n_pix * 256) + 0.5) / 256
    exact = f(xs).reshape(n_pix, 256).mean(axis=1)
    return f, exact


def run_model(scheme="exact", n_pix=32, P=8, K=4, q=0.4, T=1, S=1, sigma=3.0, seed=0, f=None,
              quantum_scale=1.0):
    """One render; returns the image (n_pix,) = deposits / (S n_uniform) with n_uniform = 1."""
    rng = np.random.default_rng(seed)
    if f is None:
        f, _ = bump_target(n_pix)
    M = K / q
    xs = (np.arange(n_pix * 256) + 0.5) / 256
    E = float(f(xs).mean())          # Ẽ: exact (the driver's comes from a separate pre-pass)
    e_d = E / M
    img = np.zeros(n_pix)

    def dep(x, w):
        np.add.at(img, np.clip(np.floor(x).astype(int), 0, n_pix - 1), w)

    def mutate(x, m):
        """K expected-value mutations of every chain; returns new states and acceptance rates."""
        x = x.copy()
        acc = np.zeros(x.size)
        qd = e_d * m * quantum_scale
        for _ in range(K):
            y = x + sigma * rng.standard_normal(x.size)
            inside = (y >= 0) & (y < n_pix)
            a = np.where(inside, np.minimum(1.0, f(np.clip(y, 0, n_pix - 1e-9)) / f(x)), 0.0)
            dep(y[inside], (a * qd)[inside])
            dep(x, (1 - a) * qd)
            move = rng.random(x.size) < a
            x[move] = y[move]
            acc += a
        return x, acc / K

    for s in range(S):
        pos = np.arange(n_pix) + rng.random(n_pix)
        order = rng.permutation(n_pix)
        W = f(pos)
        nc = np.floor(rng.random(n_pix) + W / (M * e_d)).astype(int)
        if scheme == "exact":
            x = np.zeros(0)
            m = np.zeros(0)
            cursor, pending, steps = 0, deque(), 0
            while True:
                if steps < T:
                    free = P - x.size
                    new = []
                    while free > 0:
                        if pending:
                            si, left = pending[0]
                            take = min(left, free)
                            new += [si] * take
                            free -= take
                            if take == left:
                                pending.popleft()
                            else:
                                pending[0] = (si, left - take)
                        elif cursor < n_pix:
                            si = order[cursor]
                            cursor += 1
                            if nc[si] > 0:
                                pending.append((si, nc[si]))
                        else:
                            break
                    x = np.concatenate([x, pos[new]])
                    m = np.concatenate([m, np.ones(len(new))])
                else:
                    if cursor < n_pix:                       # T cap: pay the unreached seeds
                        rest = order[cursor:]
                        dep(pos[rest], W[rest])
                        cursor = n_pix
                    while pending and P - x.size > 0:        # drain: pending chains of started seeds
                        si, left = pending.popleft()
                        take = min(left, P - x.size)
                        x = np.concatenate([x, np.full(take, pos[si])])
                        m = np.concatenate([m, np.ones(take)])
                        if take < left:
                            pending.appendleft((si, left - take))
                if x.size == 0 and not pending and cursor >= n_pix:
                    break
                x, _ = mutate(x, m)
                keep = rng.random(x.size) < 1 - q
                x, m = x[keep], m[keep]
                steps += 1
        elif scheme == "old":
            x = np.zeros(0)
            m = np.zeros(0)
            left = np.zeros(0, int)
            sp = np.zeros(0)
            cursor = 0
            for t in range(T):
                free = P - x.size
                while free > 0 and cursor < n_pix:
                    si = order[cursor]
                    cursor += 1
                    if nc[si] > 0:
                        x = np.append(x, pos[si]); m = np.append(m, 1.0)
                        left = np.append(left, nc[si] - 1); sp = np.append(sp, pos[si])
                        free -= 1
                if x.size == 0:
                    continue
                x, acc = mutate(x, m)
                score = 1.5 - acc
                c = np.clip((1 - q) * score / score.mean(), 0.1, 1.0)
                cont = rng.random(x.size) < c
                m = np.where(cont, m * (1 - q) / c, m)
                restart = ~cont & (left > 0)
                x = np.where(restart, sp, x)
                m = np.where(restart, 1.0, m)
                left = np.where(restart, left - 1, left)
                keep = cont | restart
                x, m, left, sp = x[keep], m[keep], left[keep], sp[keep]
            if cursor < n_pix:                               # unused pool positions: their PT estimate
                rest = order[cursor:]
                dep(pos[rest], W[rest])
            dep(x, (m + left) * e_d * K / q)                 # truncation at the current path
        else:
            raise ValueError(scheme)
    return img / S


def model_bias(scheme="exact", runs=4000, seed=0, **kw):
    """Mean image over ``runs`` renders relative to the exact pixel integrals: (ratio, standard error),
    both (n_pix,)."""
    n_pix = kw.get("n_pix", 32)
    f, exact = bump_target(n_pix, kw.pop("period", 32))
    imgs = np.array([run_model(scheme, seed=seed * 1_000_003 + r, f=f, **kw) for r in range(runs)])
    return imgs.mean(0) / exact, imgs.std(0, ddof=1) / math.sqrt(runs) / exact
