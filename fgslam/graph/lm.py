"""Levenberg–Marquardt as GTSAM runs it, without the hopeless damping search at the optimum.

GTSAM's bearing factors linearize a ``Unit3`` error with a Jacobian that is exact only at zero
error (about 1 % off at the residuals of a 3D solve), so at the optimum the linear model
promises a decrease the cost does not follow: LM then rejects every damping from the last
accepted one (1e-8) up to its bound (1e5), thirteen eliminations for nothing — 2.1 of 3.0 s on
1,000 indoor-3d snapshots. GTSAM ends that search early only when a rejected step changes the
cost by less than ``relativeErrorTol`` times it, which the tolerance convergence needs (1e-8)
never allows.

Here GTSAM's iterations and its convergence rules run unchanged, one ``iterate()`` at a time,
but in the end-game — from the first iteration that lowered the cost by less than ``END_GAME``
of it — the damping search may rise only ``SEARCH_DECADES`` decades above the damping accepted
there.

Assumption: near convergence a step rejected at the damping accepted when the end-game began
and at ten times it is a model the cost does not follow, not a step too long; the solve ends
there as GTSAM's does at its bound. (Seen: a step accepted at the first damping, a slow crawl
whose steps fail once and pass at ten times the damping — both go on — or rejections through
eleven decades and more, after which an accepted step gains under 1e-7 of the cost.) Where
GTSAM's search fails to its bound, the result is its ``optimize()``'s to the bit; where it would
succeed only above the cap, the solve ends a crawl earlier (``tools/bench_batch_lm.py``). The
iSAM2 run's final polish keeps GTSAM's LM: its time is not a step's, and the online figures stay
GTSAM's to the bit.
"""

from __future__ import annotations

import math

import gtsam

#: An iteration that lowered the cost by less than this fraction of it starts the end-game.
END_GAME = 1e-2
#: In the end-game, the damping search stops this many decades above the last accepted damping.
SEARCH_DECADES = 2
#: GTSAM's defaults, named: the first damping and its upper bound.
LAMBDA_INITIAL = 1e-5
LAMBDA_UPPER = 1e5


def lm_params(
    max_iterations: int,
    relative_error_tol: float,
    absolute_error_tol: float | None = None,
    ordering: gtsam.Ordering | None = None,
    lambda_initial: float = LAMBDA_INITIAL,
    lambda_upper: float = LAMBDA_UPPER,
) -> gtsam.LevenbergMarquardtParams:
    """GTSAM's LM parameters with these tolerances (the absolute one GTSAM's default when
    ``None``), elimination ``ordering`` (COLAMD when ``None``) and damping range."""
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(max_iterations)
    params.setRelativeErrorTol(relative_error_tol)
    if absolute_error_tol is not None:
        params.setAbsoluteErrorTol(absolute_error_tol)
    if ordering is not None:
        params.setOrdering(ordering)
    params.setlambdaInitial(lambda_initial)
    params.setlambdaUpperBound(lambda_upper)
    return params


def converged_gtsam(params: gtsam.LevenbergMarquardtParams, before: float, after: float) -> bool:
    """GTSAM's ``checkConvergence``: the error at or below ``errorTol``, or its decrease at or
    below the relative or the absolute tolerance (an increase counts as converged)."""
    if after <= params.getErrorTol():
        return True
    decrease = before - after
    rel = params.getRelativeErrorTol()
    return bool((rel and decrease / before <= rel) or decrease <= params.getAbsoluteErrorTol())


def levenberg_marquardt(
    graph: gtsam.NonlinearFactorGraph,
    values: gtsam.Values,
    max_iterations: int,
    relative_error_tol: float,
    absolute_error_tol: float | None = None,
    cap_end_game: bool = True,
) -> tuple[gtsam.Values, int]:
    """``(values, iterations)`` of LM on ``graph`` from ``values``: GTSAM's ``optimize()``
    with the end-game's damping search capped (module docstring) when ``cap_end_game``; the
    cap costs one optimizer more (an error evaluation), so graphs without ``Unit3`` bearings
    (2D: ``Rot2`` errors, exact Jacobians) go without it. Raises GTSAM's ``RuntimeError`` as
    ``optimize()`` does."""
    # One ordering for every optimizer made here: the COLAMD GTSAM would compute for each.
    ordering = gtsam.Ordering.ColamdNonlinearFactorGraph(graph)

    def params(lam: float, upper: float) -> gtsam.LevenbergMarquardtParams:
        return lm_params(
            max_iterations, relative_error_tol, absolute_error_tol, ordering, lam, upper
        )

    base = params(LAMBDA_INITIAL, LAMBDA_UPPER)
    optimizer = gtsam.LevenbergMarquardtOptimizer(graph, values, base)
    current, iterations, capped = optimizer.error(), 0, False
    if current <= base.getErrorTol() or max_iterations <= 0:
        return optimizer.values(), 0
    while True:
        before = current
        done = optimizer.iterations()
        optimizer.iterate()
        iterations += optimizer.iterations() - done
        current = optimizer.error()
        # GTSAM's loop: on while iterations < max, not converged and the error before finite.
        if iterations >= max_iterations or converged_gtsam(base, before, current):
            break
        if not math.isfinite(before):
            break
        if cap_end_game and not capped and before - current < END_GAME * before:
            # The end-game: one optimizer more, from here, its damping search capped.
            lam = optimizer.lambda_()
            upper = min(LAMBDA_UPPER, lam * 10.0**SEARCH_DECADES)
            optimizer = gtsam.LevenbergMarquardtOptimizer(
                graph, optimizer.values(), params(lam, upper)
            )
            capped = True
    return optimizer.values(), iterations
