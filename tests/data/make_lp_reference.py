#!/usr/bin/env python3
"""Independent reference values for scalar LP modes of a step-index fibre.

This script is an *independent* check on the Rust code of this project: it
uses only scipy's Bessel functions (scipy.special.jv / kve) and scipy's root
finder (scipy.optimize.brentq), none of the project's own numerics.  Its
output, tests/data/lp_modes_scipy.json, is committed so the Rust tests can
compare against it without needing Python.

Physics (weakly guiding, scalar LP modes).  Core radius a, core index n1,
cladding index n2, wavelength lam, k = 2*pi/lam, V = k*a*sqrt(n1^2 - n2^2).
For azimuthal order l >= 0 the guided modes are the roots u in (0, V) of

    u * J_{l+1}(u) / J_l(u) = w * K_{l+1}(w) / K_l(w),   w = sqrt(V^2 - u^2).

The radial order m = 1, 2, ... counts roots in increasing u, and the
effective index is neff = sqrt(n1^2 - (u / (k*a))^2).  Every LP_lm with
l > 0 exists in two orientations (cos l*phi and sin l*phi), so the mode
count "with orientations" counts those twice.

Root finding.  To remove the poles of the left-hand side (zeros of J_l) we
multiply through by J_l(u) and use

    G(u) = u * J_{l+1}(u) - w * [K_{l+1}(w) / K_l(w)] * J_l(u),

which is continuous on (0, V): J_l is entire and the ratio K_{l+1}/K_l is
finite for w > 0.  The ratio is formed from the exponentially scaled kve so
it neither overflows (small w, large l) nor underflows (large w).  G is
sampled on a fine grid in (1e-9, V*(1 - 1e-12)), each sign change is
refined with brentq (xtol=1e-15, rtol=4*eps), and any refined "root" where
|G| is not small relative to |G| at the bracket ends is rejected as a false
sign change.  l is increased until an order has no root.

Sanity checks (asserted): the found mode set equals the set predicted by
the cut-offs (LP_lm cuts off at the m-th zero of J_{l-1}; for l = 0 the
zeros of J_1 counted from 0, so LP01 has no cut-off), also against a
hard-coded table of cut-off values; each root satisfies the equivalent
recurrence form u J_{l-1}(u)/J_l(u) = -w K_{l-1}(w)/K_l(w); n2 < neff < n1.

Reproduce (from the repository root):

    python3 -m venv /tmp/lpvenv
    /tmp/lpvenv/bin/pip install numpy scipy
    /tmp/lpvenv/bin/python tests/data/make_lp_reference.py

(or plain `python3 tests/data/make_lp_reference.py` where numpy and scipy
are installed).  It writes tests/data/lp_modes_scipy.json next to itself.
"""

import json
import math
import os
import sys

import numpy as np
import scipy
from scipy.optimize import brentq
from scipy.special import jn_zeros, jv, kve

EPS = np.finfo(float).eps
N_GRID = 20000  # sample points for the sign-change scan, per l

# ---------------------------------------------------------------------------
# Cases.  Indices for the "paper" and V-parametrised cases share NA = 0.125.
# ---------------------------------------------------------------------------
LAM = 1.55
N1_NA = 1.4504
N2_NA = math.sqrt(1.4504**2 - 0.125**2)  # so that NA = sqrt(n1^2-n2^2) = 0.125


def radius_for_v(v, lam, na):
    """Core radius (um) giving normalised frequency v."""
    return v * lam / (2.0 * math.pi * na)


CASES = {
    "paper_entrance": dict(a=18.5, n1=N1_NA, n2=N2_NA, lam=LAM),
    "paper_smf_core": dict(a=2.2, n1=1.46076, n2=1.4504, lam=LAM),
    "smf28_like": dict(a=4.1, n1=1.4492, n2=1.444, lam=LAM),
    "v_8p5": dict(a=radius_for_v(8.5, LAM, 0.125), n1=N1_NA, n2=N2_NA, lam=LAM),
    "v_5": dict(a=radius_for_v(5.0, LAM, 0.125), n1=N1_NA, n2=N2_NA, lam=LAM),
}

# Expected total mode counts (orientations counted) where the brief fixes them.
EXPECTED_COUNT = {"paper_entrance": 23, "v_8p5": 19, "paper_smf_core": 1}

# Hard-coded LP cut-off values (V), independent of scipy, for a cross-check.
CUTOFF_TABLE = {
    (0, 1): 0.0, (1, 1): 2.405, (2, 1): 3.832, (0, 2): 3.832, (3, 1): 5.136,
    (1, 2): 5.520, (4, 1): 6.380, (2, 2): 7.016, (0, 3): 7.016, (5, 1): 7.588,
    (3, 2): 8.417, (1, 3): 8.654, (6, 1): 8.771,
}


# ---------------------------------------------------------------------------
# Characteristic function and root finding
# ---------------------------------------------------------------------------
def k_ratio(nu_num, nu_den, w):
    """K_{nu_num}(w) / K_{nu_den}(w) via scaled kve (exp factors cancel)."""
    return kve(nu_num, w) / kve(nu_den, w)


def char_fn(u, l, v):
    """G(u) = u J_{l+1}(u) - w K_{l+1}(w)/K_l(w) J_l(u), pole-free on (0, V)."""
    w = np.sqrt(np.maximum(v * v - u * u, 0.0))
    return u * jv(l + 1, u) - w * k_ratio(l + 1, l, w) * jv(l, u)


def roots_for_l(l, v):
    """All roots u in (0, V) of the LP_l characteristic equation, ascending."""
    lo, hi = 1e-9, v * (1.0 - 1e-12)
    grid = np.linspace(lo, hi, N_GRID)
    g = char_fn(grid, l, v)
    roots = []
    for i in range(len(grid) - 1):
        ga, gb = g[i], g[i + 1]
        if ga == 0.0:
            # exact hit on a grid point (practically never happens)
            roots.append(float(grid[i]))
            continue
        if not (np.isfinite(ga) and np.isfinite(gb)) or ga * gb > 0.0:
            continue
        r = brentq(lambda x: float(char_fn(x, l, v)), grid[i], grid[i + 1],
                   xtol=1e-15, rtol=4 * EPS, maxiter=500)
        # Guard against a false sign change (e.g. a jump): at a true root
        # |G| must be tiny compared with |G| at the bracket ends.
        scale = max(abs(ga), abs(gb))
        if abs(char_fn(r, l, v)) > 1e-6 * scale:
            print(f"  rejected false sign change l={l} near u={r}", file=sys.stderr)
            continue
        roots.append(float(r))
    return roots


def solve_case(a, n1, n2, lam):
    k = 2.0 * math.pi / lam
    v = k * a * math.sqrt(n1 * n1 - n2 * n2)
    modes = []
    l = 0
    while True:
        us = roots_for_l(l, v)
        if not us:
            break
        for m, u in enumerate(us, start=1):
            w = math.sqrt(v * v - u * u)
            neff = math.sqrt(n1 * n1 - (u / (k * a)) ** 2)
            modes.append(dict(l=l, m=m, u=u, w=w, neff=neff))
        l += 1
    modes.sort(key=lambda d: d["neff"], reverse=True)
    return v, modes


# ---------------------------------------------------------------------------
# Sanity checks
# ---------------------------------------------------------------------------
def cutoff(l, m):
    """Cut-off V of LP_lm: m-th zero of J_{l-1} (J_{-1} = -J_1; l=0 counts 0)."""
    if l == 0:
        return 0.0 if m == 1 else float(jn_zeros(1, m - 1)[-1])
    return float(jn_zeros(l - 1, m)[-1])


def predicted_modes(v):
    """Set of (l, m) with cut-off below v."""
    out = set()
    l = 0
    while cutoff(l, 1) < v:
        m = 1
        while cutoff(l, m) < v:
            out.add((l, m))
            m += 1
        l += 1
    return out


def check_case(name, v, n1, n2, modes):
    found = {(d["l"], d["m"]) for d in modes}
    pred = predicted_modes(v)
    assert found == pred, f"{name}: found {sorted(found)} vs cut-offs {sorted(pred)}"
    # hard-coded table: every tabulated mode must be present iff V > cut-off
    # (skip modes within 1e-3 of the table's rounded value)
    for lm, vc in CUTOFF_TABLE.items():
        if abs(v - vc) > 1e-3:
            assert (lm in found) == (v > vc), f"{name}: LP{lm} vs table cut-off {vc}"
    for d in modes:
        l, u, w = d["l"], d["u"], d["w"]
        assert 0.0 < u < v and n2 < d["neff"] < n1
        # equivalent form from the Bessel recurrences:
        #   u J_{l-1}(u) / J_l(u) = -w K_{l-1}(w) / K_l(w)
        lhs = u * jv(l - 1, u)
        rhs = -w * k_ratio(l - 1, l, w) * jv(l, u)
        assert abs(lhs - rhs) <= 1e-9 * max(1.0, abs(lhs), abs(u * jv(l + 1, u))), \
            f"{name}: LP{l}{d['m']} fails recurrence form ({lhs} vs {rhs})"
    count = sum(1 if d["l"] == 0 else 2 for d in modes)
    if name in EXPECTED_COUNT:
        assert count == EXPECTED_COUNT[name], f"{name}: {count} modes"
    return count


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    out = {
        "generator": "tests/data/make_lp_reference.py",
        "scipy_version": scipy.__version__,
        "numpy_version": np.__version__,
        "equation": (
            "Scalar weakly-guiding LP modes of a step-index fibre: for azimuthal "
            "order l >= 0, roots u in (0, V) of u J_{l+1}(u) / J_l(u) = "
            "w K_{l+1}(w) / K_l(w) with w = sqrt(V^2 - u^2), V = k a sqrt(n1^2 - n2^2), "
            "k = 2 pi / lambda; m counts roots from 1 in increasing u; "
            "neff = sqrt(n1^2 - (u / (k a))^2). Mode count with orientations counts "
            "each l > 0 mode twice (cos and sin)."
        ),
        "cases": {},
    }
    for name, c in CASES.items():
        v, modes = solve_case(c["a"], c["n1"], c["n2"], c["lam"])
        count = check_case(name, v, c["n1"], c["n2"], modes)
        out["cases"][name] = {
            "core_radius_um": c["a"],
            "n_core": c["n1"],
            "n_clad": c["n2"],
            "wavelength_um": c["lam"],
            "V": v,
            "mode_count_with_orientations": count,
            "modes": modes,
        }
        print(f"{name}: a = {c['a']!r} um, n1 = {c['n1']!r}, n2 = {c['n2']!r}, "
              f"lam = {c['lam']} um, V = {v:.6f}, {count} modes with orientations")
        for d in modes:
            print(f"    LP{d['l']}{d['m']:<3d} cutoff {cutoff(d['l'], d['m']):7.4f}  "
                  f"u = {d['u']:.12f}  w = {d['w']:.12f}  neff = {d['neff']:.15f}")
    path = os.path.join(here, "lp_modes_scipy.json")
    with open(path, "w") as f:
        json.dump(out, f, indent=1)
        f.write("\n")
    print(f"all sanity checks passed; wrote {path}")


if __name__ == "__main__":
    main()
