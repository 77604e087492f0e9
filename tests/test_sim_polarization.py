"""The polarimetric reflection model against hand-computed Fresnel cases, and 2D unchanged."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from fgslam.errors import ScenarioError
from fgslam.scenario.load import load_scenario, parse_scenario
from fgslam.sim.channel import observe, trace_scenario
from fgslam.sim.polarization import polarimetric_gain_db, polarization_components
from fgslam.sim.power import fresnel_coefficients, fresnel_gain_db
from fgslam.types import rotation_from_ypr

EPS = complex(5.24, -0.35)  # concrete-like, lossy
V, H = polarization_components("V"), polarization_components("H")


def _snell(theta: np.ndarray, eps: complex) -> tuple[np.ndarray, np.ndarray]:
    """Fresnel's equations written with the refraction angle (Snell), η1 = 1, η2 = ε."""
    c1 = np.cos(theta)
    n2 = np.sqrt(eps + 0j)
    c2 = np.sqrt(1.0 - np.sin(theta) ** 2 / eps + 0j)
    return (c1 - n2 * c2) / (c1 + n2 * c2), (n2 * c1 - c2) / (n2 * c1 + c2)


def _one_bounce(tx, rx, normal, pol_tx, pol_rx=None, eps=EPS, ypr_tx=(0.0, 0.0, 0.0)):
    """Gain [dB] of the specular bounce tx → plane through the origin with ``normal`` → rx."""
    tx, rx, n = (np.asarray(v, float)[None] for v in (tx, rx, normal))
    image = tx - 2.0 * (tx @ n[0])[:, None] * n
    t = (image @ n[0]) / ((image - rx) @ n[0])
    por = image + t[:, None] * (rx - image)
    r_tx = rotation_from_ypr(np.array([ypr_tx]))
    eye = np.eye(3)[None]
    pol_rx = pol_tx if pol_rx is None else pol_rx
    perm = np.array([eps])
    gain = polarimetric_gain_db([tx, por, rx], [n], [perm], r_tx, eye, pol_tx, pol_rx)
    cos_inc = abs(float((((por - tx) / np.linalg.norm(por - tx)) @ n[0])[0]))
    return float(gain[0]), cos_inc


def test_fresnel_coefficients_match_the_snell_form_at_several_angles() -> None:
    theta = np.radians([0.0, 15.0, 30.0, 45.0, 60.0, 75.0, 89.0])
    te, tm = fresnel_coefficients(np.cos(theta), EPS)
    te_ref, tm_ref = _snell(theta, EPS)
    np.testing.assert_allclose(te, te_ref, atol=1e-12)
    np.testing.assert_allclose(tm, tm_ref, atol=1e-12)
    np.testing.assert_allclose(20 * np.log10(np.abs(te)), fresnel_gain_db(np.cos(theta), EPS, "te"))


@pytest.mark.parametrize("height", [0.3, 1.0, 2.5, 6.0])
def test_vertical_polarization_is_tm_over_a_floor(height: float) -> None:
    gain, c = _one_bounce([0.0, 0.0, height], [4.0, 1.0, 1.2], [0.0, 0.0, 1.0], V)
    _, tm = _snell(np.arccos(c), EPS)
    assert gain == pytest.approx(20 * np.log10(abs(tm)), abs=1e-9)
    # the one-polarization TE model is what the issue measured 11-14 dB off on floors
    assert abs(gain - fresnel_gain_db(np.array([c]), EPS, "te")[0]) > 0.5


@pytest.mark.parametrize("x", [0.5, 2.0, 5.0])
def test_vertical_polarization_is_te_at_a_wall_and_horizontal_tm(x: float) -> None:
    tx, rx, wall = [x, 0.0, 1.5], [1.0, 3.0, 1.5], [1.0, 0.0, 0.0]  # level path, wall x = 0
    gain_v, c = _one_bounce(tx, rx, wall, V)
    gain_h, _ = _one_bounce(tx, rx, wall, H)
    te, tm = _snell(np.arccos(c), EPS)
    assert gain_v == pytest.approx(20 * np.log10(abs(te)), abs=1e-9)
    assert gain_h == pytest.approx(20 * np.log10(abs(tm)), abs=1e-9)
    # horizontal over the floor is TE
    gain_hf, cf = _one_bounce([0.0, 0.0, x], [3.0, 0.5, 1.0], [0.0, 0.0, 1.0], H)
    assert gain_hf == pytest.approx(20 * np.log10(abs(_snell(np.arccos(cf), EPS)[0])), abs=1e-9)


def test_a_lossless_mirror_conserves_power_over_both_receive_polarizations() -> None:
    """An oblique double bounce off near-perfect conductors: the field's power lands on V and H."""
    mirror = np.array([complex(1.0, -1e24)])  # |Γ| = 1 to 1e-11
    tx = np.array([[0.4, 0.7, 2.1]])
    n1, n2 = np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 0.0, 1.0]])  # wall x = 0, floor z = 0
    rx = np.array([[3.0, 2.5, 0.9]])
    image = tx * [-1.0, 1.0, -1.0]  # the tx mirrored in both planes (they are perpendicular)
    d = rx - image
    p2 = image + (-image[0, 2] / d[0, 2]) * d  # floor crossing, found backwards from rx
    p1 = (tx * [-1.0, 1.0, 1.0]) + (-(tx[0, 0] * -1.0) / (p2 - tx * [-1, 1, 1])[0, 0]) * (
        p2 - tx * [-1.0, 1.0, 1.0]
    )
    assert abs(p1[0, 0]) < 1e-12 and abs(p2[0, 2]) < 1e-12
    r = rotation_from_ypr(np.array([[0.3, 0.2, -0.4]]))  # a tilted transmitter
    eye = np.eye(3)[None]
    args = ([tx, p1, p2, rx], [n1, n2], [mirror, mirror], r, eye, V)
    total = sum(10 ** (polarimetric_gain_db(*args, rx_pol)[0] / 10) for rx_pol in (V, H))
    assert total == pytest.approx(1.0, abs=1e-9)
    one = 10 ** (polarimetric_gain_db(*args, V)[0] / 10)
    assert 0.01 < one < 0.99  # the tilted antenna's field is split between V and H


def test_a_rolled_antenna_loses_the_mismatch_on_the_line_of_sight() -> None:
    tx, rx = np.array([[0.0, 0.0, 1.0]]), np.array([[5.0, 0.0, 1.0]])
    for roll in (0.0, 0.3, 1.0):
        r = rotation_from_ypr(np.array([[0.0, 0.0, roll]]))
        gain = polarimetric_gain_db([tx, rx], [], [], r, np.eye(3)[None], V, V)[0]
        assert gain == pytest.approx(20 * np.log10(np.cos(roll)), abs=1e-9)


def _power(name: str, overrides: list[str]) -> np.ndarray:
    sc = load_scenario(name, overrides)
    return observe(sc, trace_scenario(sc)).power_dbm


def test_2d_results_are_unchanged_to_the_bit() -> None:
    """2D: vertical walls, so V is TE everywhere (as before) and H is TM."""
    base = _power("thesis-room-2d", [])
    np.testing.assert_array_equal(
        base,
        _power(
            "thesis-room-2d",
            ['radio.reflection.model="fresnel"', 'radio.reflection.polarization="te"'],
        ),
    )
    h = _power("thesis-room-2d", ['radio.polarization="H"'])
    np.testing.assert_array_equal(
        h, _power("thesis-room-2d", ['radio.reflection.polarization="tm"'])
    )
    assert not np.array_equal(base, h)


def test_the_one_polarization_key_keeps_the_old_3d_model() -> None:
    old = _power("indoor-3d", ['radio.reflection.polarization="te"'])
    new = _power("indoor-3d", [])
    sc = load_scenario("indoor-3d")
    geo = trace_scenario(sc)
    kind = np.array([sc.scene.faces.face(f).object_name if f >= 0 else "" for f in geo.faces[:, 0]])
    single = geo.order == 1
    flat = single & np.isin(kind, ["floor", "ceiling"])
    walls = single & (kind == "room")
    assert np.median(np.abs(new - old)[flat]) > 3.0  # floors and ceilings now TM
    assert np.median(np.abs(new - old)[walls]) < 0.5  # walls stay close to TE


def _tree_3d() -> dict:
    return {
        "name": "p",
        "dimension": 3,
        "scene": {"room": {"size_m": [6.0, 5.0, 3.0]}},
        "anchors": [{"id": 0, "position_m": [0.5, 0.5, 2.0]}],
        "trajectory": {"kind": "points", "points_m": [[3.0, 3.0, 1.0]]},
    }


def test_polarization_values_are_checked() -> None:
    tree = _tree_3d()
    tree["radio"] = {"polarization": [1.0, 1.0]}
    sc = parse_scenario(copy.deepcopy(tree), "p.toml")
    np.testing.assert_allclose(polarization_components(sc.cfg.radio.polarization), [0.5**0.5] * 2)
    for bad, needle in (
        ({"polarization": [0.0, 0.0]}, "radio.polarization"),
        ({"polarization": "X"}, "radio.polarization"),
        ({"polarization": "V", "reflection": {"polarization": "te"}}, "not both"),
    ):
        t = copy.deepcopy(tree)
        t["radio"] = bad
        with pytest.raises(ScenarioError, match=needle):
            parse_scenario(t, "p.toml")
    t = copy.deepcopy(tree)
    t.update(dimension=2, scene={"room": {"size_m": [6.0, 5.0]}})
    t["anchors"][0]["position_m"] = [0.5, 0.5]
    t["trajectory"]["points_m"] = [[3.0, 3.0]]
    t["radio"] = {"polarization": [1.0, 1.0]}
    with pytest.raises(ScenarioError, match=r"radio\.polarization: a 2D scene takes"):
        parse_scenario(t, "p.toml")
