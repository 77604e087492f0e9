"""Where figs. 3.8–3.12 read the thesis other than as written: the obstacle-mapping equations,
the anchor-count bounds (eqs. 3.51–3.60) and the scene the thesis does not give.

Figs. 3.6–3.7's readings are :data:`fgslam.classic.mosaic.DEVIATIONS`, where their estimators
live.
"""

from __future__ import annotations

#: (equations, how fgslam reads them), in the order REPRODUCTION.md lists them.
ANCHORS_AND_MAPS: list[tuple[str, str]] = [
    (
        "eq. 3.1",
        "eq. 3.1, y = yp + α (x − xp) with α the slope of the line orthogonal to the side, taken "
        "through pM with α the slope of [pV pT] (section 3.4.2), is the anchor–VA line, not the "
        "side, which is y = yM − (x − xM)/α; α is infinite for a side parallel to the x-axis "
        "and the side's slope −1/α for one parallel to the y-axis. A side is kept in normal form "
        "n·x = d (n = (pT − pV)/|pT − pV|, d = n·pM, eqs. 3.41–3.42; "
        "`fgslam.classic.obstacles.bisector_sides`, α = n_y/n_x still reported)",
    ),
    (
        "eq. 3.44",
        "inv(diag(n_i·w_i)) and the transposes are the scalar 1/(n_i·w_i) per virtual anchor: "
        "pS_i = pR + s_i w_i, s_i = n_i·(pM_i − pR)/(n_i·w_i); PoRs with s ∉ (0, 1) (receiver "
        "behind the side) or n·w = 0 are flagged",
    ),
    (
        "section 3.4.3 (approach 1)",
        "the energy detector's threshold 'set to maximize the probability of detection' is the "
        "Neyman–Pearson threshold at a stated false-alarm probability; each limit is placed "
        "halfway between the PoRs of the last receiver position inside the region of reflection "
        "and the first outside it (exact to half the PoR spacing)",
    ),
    (
        "section 3.4.4",
        "K-means with 'the sum of absolute differences approach' giving centroids that 'represent "
        "the component-wise median' is K-means with the city-block (L1) distance (MATLAB's "
        "'cityblock'), i.e. K-medians: L1 assignment and median update, iterated until the "
        "labels stop changing (at most 100 passes), started from the labels of scipy's L2 "
        "kmeans2 (k-means++ start, fixed seed)",
    ),
    (
        "eqs. 3.51–3.52",
        "the Fisher matrix of eq. 3.50 is right, but its trace-of-inverse sums sin²(θi − θk) over "
        "ordered pairs (twice the determinant), so eqs. 3.51/3.52 are half the proper tr F⁻¹; "
        "eq. 3.51 also keeps only pairs of one anchor's paths (the determinant's cross-anchor "
        "terms are dropped), so it does not fall like 1/M. Both are plotted beside the proper "
        "bound. Eqs. 3.45–3.46 normalize the Gaussian by 1 − 2Q(π/2σ), the mass of "
        "[θ − π/2, θ + π/2]: a truncation to the thesis' [0, π] support only for θ = π/2. Our "
        "AoAs cover (−π, π] (anchors and VAs all around the receiver), so that support does not "
        "apply: the AoA error is an untruncated Gaussian on the wrapped residual (the mass it "
        "puts beyond ±π, Q(π/σ), is below 1e-55 up to σ = 0.2 rad). Eq. 3.48's missing ½ does "
        "not reach eq. 3.50",
    ),
    (
        "eqs. 3.56–3.57",
        "M(L−1)/(c²σ_T²) is the Fisher information of one range that every RDoA measures, not "
        "of a position; the position bound (RDoAs of M anchors' wall VAs, i.i.d. as in eq. 3.55) "
        "is computed beside it and is never below it. Eq. 3.57 is applied as written and, for "
        "the position bound, as the least M meeting the target",
    ),
    (
        "eqs. 3.58–3.60",
        "read like chapter 2's identical eq. 2.41 (`fgslam.classic.bounds2.crlb_rss_thesis`): "
        "the 'log 10' in b = 10η/(σ log 10) is ln 10 (the log-normal density's 10/ln 10 in eq. "
        "3.58), the log of ρ/ρ̃ is log10 (eq. 3.59's 1/ln 10 comes from differentiating it). "
        "Eq. 3.60 at ρ̃ = ρ is then ln²10 ≈ 5.30 times the Fisher bound of one range common to "
        "all paths; no single reading of 'log' makes eqs. 3.58–3.60 all consistent (the "
        "exponent of eq. 3.58 is the Gaussian shadowing's only with b = 10η/σ, which would make "
        "eq. 3.60 that range bound exactly). At ρ̃ ≠ ρ it is the observed information, and inf "
        "where its sum is not positive (ρ/ρ̃ > e). The RSS position bound is computed beside it "
        "(≥ 4/ln²10 ≈ 0.75 times it, 4 times the range bound)",
    ),
    (
        "section 3.6 (figs. 3.8–3.12)",
        "the thesis gives neither its anchor layout nor its receiver positions: M anchors are its "
        "pT = (0.2, 0.2) plus M − 1 spread along the walls 0.2 m inside (mosaic-room-2d's "
        "perimeter layout); the NLoS paths are each anchor's four first-order wall reflections; "
        "bounds are averaged (in mean square) over mosaic-room-2d's 101 trajectory positions; "
        "obstacle mapping uses 200 fixed random free receiver positions (a straight trajectory "
        "leg leaves the TDoA virtual-anchor LS singular) with the receivers known, every "
        "reflection traced and blocked against all three obstacles of mosaic-room-2d",
    ),
]
