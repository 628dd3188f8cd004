#!/usr/bin/env python3
"""Symbolic derivation of the arm model in `excavator_payload.dynamics` (sympy).

Lagrangian of the planar boom (2) – stick (3) – bucket (4) chain in the
cabin-relative absolute angles q2, q23, q234, with the cabin slewing at a
prescribed rate ω_s about its z axis (which lies `d` = slew_offset behind the
boom foot pin) and gravity g tilted by the cabin pitch φ and roll ρ.

Each link is described by its moments about its pin in link axes (ξ along the
link, η along the pin axis, ζ in-plane normal): m, ∫ξ, ∫ζ, ∫ξ², ∫ζ², ∫ξζ, ∫η²;
plane symmetry makes ∫η = ∫ξη = ∫ηζ = 0. The kinetic energy is integrated
exactly over a generic mass element, Lagrange's equations give the generalized
forces of q2, q23, q234 (= τ23, τ34, τ4), and substituting the π definitions of
`PARAM_NAMES` must leave an expression free of every other mass parameter (that
proves the parametrisation, the numeric rank check its minimality). The
resulting regressor is compared with the numpy module at random states.

Run `python tools/derive_dynamics.py [--print]`; tests import `derive()` and
`check_against_module()`.
"""
from __future__ import annotations

import argparse
import functools
import sys
import time
from pathlib import Path

import numpy as np
import sympy as sp

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

LINKS = ('boom', 'stick', 'bucket')  # absolute angles q2, q23, q234
ROWS = {'bucket': 0, 'stick': 1, 'boom': 2}  # τ4, τ34, τ23


@functools.lru_cache(maxsize=1)
def derive() -> dict:
    """Return the symbolic regressor and its symbols.

    Keys: 'Y' (3 x P sympy Matrix, rows τ4, τ34, τ23, columns PARAM_NAMES),
    'pi' (P symbols), 'state' (q, dq, ddq, omega, domega, phi, g, rho),
    'geom' (a2, a3, d), 'pi_def' (π expressed in link moments),
    'leftover' (symbols that would remain if the parametrisation were not exact),
    'residual' (τ − Y·π per row, expanded: all zero).
    """
    from excavator_payload.dynamics import PARAM_NAMES

    q = sp.symbols('q2 q23 q234')
    dq = sp.symbols('dq2 dq23 dq234')
    ddq = sp.symbols('ddq2 ddq23 ddq234')
    omega, domega = sp.symbols('omega_s domega_s')
    phi, g, rho = sp.symbols('phi g rho')
    a2, a3, d = sp.symbols('a2 a3 d', positive=True)
    xi, eta, zeta = sp.symbols('xi eta zeta')

    mom = {}
    for name in LINKS:
        mom[name] = dict(zip(
            ('m', 'mx', 'mz', 'xx', 'zz', 'xz', 'yy'),
            sp.symbols(f'm_{name} mx_{name} mz_{name} Sxx_{name} Szz_{name} Sxz_{name} '
                       f'Syy_{name}'), strict=True))

    def integrate(expr: sp.Expr, name: str) -> sp.Expr:
        """∫ expr dm over the link, expr polynomial in the element's (ξ, η, ζ)."""
        mm = mom[name]
        table = {(0, 0, 0): mm['m'], (1, 0, 0): mm['mx'], (0, 0, 1): mm['mz'],
                 (2, 0, 0): mm['xx'], (0, 0, 2): mm['zz'], (1, 0, 1): mm['xz'],
                 (0, 2, 0): mm['yy'], (0, 1, 0): 0, (1, 1, 0): 0, (0, 1, 1): 0}
        poly = sp.Poly(sp.expand(expr), xi, eta, zeta)
        total = sp.Integer(0)
        for powers, coeff in poly.terms():
            if powers not in table:
                raise ValueError(f'unexpected moment {powers}')
            total += coeff * table[powers]
        return total

    # Cabin frame: x forward, y left (pin axes), z up (slew axis through (-d, 0, 0)).
    # Link frame at absolute angle u (CCW about -y): x_l = (cos u, 0, sin u), z_l = (-sin u, 0, cos
    # u).
    def axes(u):
        return (sp.Matrix([sp.cos(u), 0, sp.sin(u)]), sp.Matrix([0, 1, 0]),
                sp.Matrix([-sp.sin(u), 0, sp.cos(u)]))

    origins = [sp.zeros(3, 1)]
    origins.append(origins[0] + a2 * axes(q[0])[0])
    origins.append(origins[1] + a3 * axes(q[1])[0])

    def ddt(expr: sp.Expr) -> sp.Expr:
        """Total time derivative along the motion (q, q̇ and ω_s vary)."""
        out = sp.diff(expr, omega) * domega
        for k in range(3):
            out += sp.diff(expr, q[k]) * dq[k] + sp.diff(expr, dq[k]) * ddq[k]
        return out

    ez = sp.Matrix([0, 0, 1])
    # world z in C
    up = sp.Matrix([sp.cos(rho) * sp.sin(phi), sp.sin(rho), sp.cos(rho) * sp.cos(phi)])
    kinetic = sp.Integer(0)
    potential = sp.Integer(0)
    for k, name in enumerate(LINKS):
        xl, yl, zl = axes(q[k])
        p = origins[k] + xi * xl + eta * yl + zeta * zl
        v = ddt(p) + omega * ez.cross(p + sp.Matrix([d, 0, 0]))
        kinetic += integrate(sp.Rational(1, 2) * v.dot(v), name)
        potential += integrate(g * up.dot(p), name)
    lagrangian = kinetic - potential

    tau_q = [sp.expand(ddt(sp.diff(lagrangian, dq[k])) - sp.diff(lagrangian, q[k]))
             for k in range(3)]

    # π in terms of the link moments (the names of PARAM_NAMES).
    pi = sp.symbols(' '.join(PARAM_NAMES))
    P = dict(zip(PARAM_NAMES, pi, strict=True))
    bo, st, bu = mom['boom'], mom['stick'], mom['bucket']
    m3, m4 = st['m'], bu['m']
    pi_def = {
        'pi_d1': bu['xx'] + bu['zz'],
        'pi_d2': st['xx'] + st['zz'] + m4 * a3**2,
        'pi_d3': bo['xx'] + bo['zz'] + (m3 + m4) * a2**2,
        'pi_s1': bu['mx'], 'pi_s2': bu['mz'],
        'pi_s3': m4 * a3 + st['mx'], 'pi_s4': st['mz'],
        'pi_s5': (m3 + m4) * a2 + bo['mx'], 'pi_s6': bo['mz'],
        'pi_w1': bu['xx'] - bu['zz'], 'pi_w2': bu['xz'],
        'pi_w3': st['xx'] - st['zz'] + m4 * a3**2, 'pi_w4': st['xz'],
        'pi_w5': bo['xx'] - bo['zz'] + (m3 + m4) * a2**2, 'pi_w6': bo['xz'],
    }
    eliminated = [mm[key] for mm in mom.values() for key in ('mx', 'mz', 'xx', 'zz', 'xz')]
    solution = sp.solve([sp.Eq(P[n], e) for n, e in pi_def.items()], eliminated, dict=True)[0]
    tau_pi = [sp.expand(t.subs(solution)) for t in tau_q]

    kept = {mm[key] for mm in mom.values() for key in ('m', 'yy')} | {domega}
    leftover = sorted((set().union(*(t.free_symbols for t in tau_pi)) & kept), key=str)

    Y = sp.zeros(3, len(pi))
    for k, name in enumerate(LINKS):
        row = ROWS[name]
        for c, sym in enumerate(pi):
            Y[row, c] = sp.diff(tau_pi[k], sym)
    residual = [sp.expand(tau_pi[k] - sum(Y[ROWS[n], c] * pi[c] for c in range(len(pi))))
                for k, n in enumerate(LINKS)]
    return {'Y': Y, 'pi': pi, 'state': (q, dq, ddq, omega, domega, phi, g, rho),
            'geom': (a2, a3, d), 'pi_def': pi_def, 'leftover': leftover,
            'residual': residual}


@functools.lru_cache(maxsize=1)
def regressor_function():
    """Numeric Y(q, dq, ddq, omega, domega, phi, g, rho, a2, a3, d) -> (3, P)."""
    out = derive()
    q, dq, ddq, omega, domega, phi, g, rho = out['state']
    args = [*q, *dq, *ddq, omega, domega, phi, g, rho, *out['geom']]
    return sp.lambdify(args, out['Y'], 'numpy')


def check_against_module(n_samples: int = 200, seed: int = 0) -> dict:
    """Compare the sympy regressor with `excavator_payload.dynamics.regressor`.

    Returns {'max_abs_err', 'max_rel_err', 'leftover', 'rank', 'n_params'}.
    """
    from excavator_payload import dynamics as dyn

    out = derive()
    f = regressor_function()
    rng = np.random.default_rng(seed)
    errs, rels, stack = [], [], []
    for _ in range(n_samples):
        geom = dyn.ArmGeometry(a2=rng.uniform(2, 7), a3=rng.uniform(1, 4),
                               slew_offset=rng.uniform(-1, 1))
        q = rng.uniform(-np.pi, np.pi, 3)
        dq, ddq = rng.normal(0, 1, 3), rng.normal(0, 3, 3)
        omega, domega = rng.normal(0, 1), rng.normal(0, 2)
        phi, rho, g = rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), 9.80665
        y_sym = np.asarray(f(*q, *dq, *ddq, omega, domega, phi, g, rho, geom.a2, geom.a3,
                             geom.slew_offset),
                           dtype=float)
        motion = dyn.Motion(q + phi, dq, ddq, phi, g * np.cos(rho), omega)
        y_num = dyn.regressor(motion, geom)[0]
        errs.append(np.abs(y_sym - y_num).max())
        rels.append(errs[-1] / max(1.0, np.abs(y_sym).max()))
        stack.append(y_sym)
    rank = int(np.linalg.matrix_rank(np.concatenate(stack, axis=0)))
    return {'max_abs_err': float(max(errs)), 'max_rel_err': float(max(rels)),
            'leftover': [str(s) for s in out['leftover']],
            'residual_zero': all(r == 0 for r in out['residual']),
            'rank': rank, 'n_params': len(out['pi'])}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--print', action='store_true',
                        help='print the simplified regressor entries')
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    out = derive()
    t1 = time.perf_counter()
    if args.print:
        names = [str(p) for p in out['pi']]
        for row, label in enumerate(('tau4', 'tau34', 'tau23')):
            for c, name in enumerate(names):
                entry = out['Y'][row, c]
                if entry != 0:
                    print(f'{label:6s} {name:6s} {sp.trigsimp(sp.factor_terms(entry))}')
    report = check_against_module()
    t2 = time.perf_counter()
    print(f'derivation {t1 - t0:.2f} s, check {t2 - t1:.2f} s')
    print(f"leftover symbols after substituting pi: {report['leftover'] or 'none'}")
    print(f"Y·pi reproduces the Lagrangian torques exactly: {report['residual_zero']}")
    print(f"max |Y_sympy - Y_numpy| = {report['max_abs_err']:.3e} (rel "
          f"{report['max_rel_err']:.3e})")
    print(f"rank of stacked Y = {report['rank']} of {report['n_params']}")
    ok = (not report['leftover'] and report['residual_zero'] and report['max_rel_err'] < 1e-10
          and report['rank'] == report['n_params'])
    print('OK' if ok else 'MISMATCH')
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
