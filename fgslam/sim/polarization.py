"""The polarimetric reflection model of a specular path in 3D (field vectors and Jones matrices).

The transmit antenna radiates a linearly polarized field ``e_tx = c_θ θ̂ + c_φ φ̂`` in its own
spherical basis (``"V"``: θ̂, ``"H"``: φ̂; Sionna RT's ``polarization_model="tr38901_2"`` with slant
angle 0 or π/2), carried to the world frame by the antenna's rotation. At every bounce the field is
split into its TE part (along ``e_⊥ = k_i × n / |k_i × n|``, perpendicular to the plane of
incidence) and its TM part (along ``e_∥ = e_⊥ × k``), scaled by ``Γ_TE`` and ``Γ_TM`` of the face's
material (:func:`fgslam.sim.power.fresnel_coefficients`) and rebuilt in the reflected wave's basis:
a double bounce is the product of two such Jones matrices, each in its own local basis (ITU-R
P.2040; Sionna RT's primer, eq. "fresnel_in_vectors"). The received amplitude is the projection of
the arriving field on the receive antenna's polarization ``f_rx`` (same definition, its own frame);
the gain is ``|f_rxᵀ T e_tx|²``. With both antennas vertical and upright, the line of sight keeps
0 dB, a vertical wall sees TE and a horizontal floor or ceiling TM; a tilted antenna also loses
power to the polarization mismatch of the line of sight.
"""

from __future__ import annotations

import numpy as np

from fgslam.sim.power import fresnel_coefficients

#: Polarization names and their (c_θ, c_φ) components in the antenna's spherical basis.
NAMED_POLARIZATIONS: dict[str, tuple[float, float]] = {"V": (1.0, 0.0), "H": (0.0, 1.0)}


def polarization_components(value: str | list[float]) -> np.ndarray:
    """``[2]`` unit (c_θ, c_φ) of a ``radio.polarization`` value (``"V"``, ``"H"`` or a pair)."""
    if isinstance(value, str):
        return np.array(NAMED_POLARIZATIONS[value])
    v = np.asarray(value, dtype=float)
    return v / np.linalg.norm(v)


def antenna_field(
    direction_world: np.ndarray, rotation: np.ndarray, components: np.ndarray
) -> np.ndarray:
    """World field unit vectors ``[P, 3]`` of a polarized antenna towards directions ``[P, 3]``.

    ``rotation`` ``[P, 3, 3]`` body-to-world; ``components`` ``[2]`` (c_θ, c_φ). θ̂ and φ̂ follow
    the direction's zenith and azimuth in the body frame (at the poles φ = atan2(0, 0) = 0, as in
    Sionna RT).
    """
    local = np.einsum("pji,pj->pi", rotation, direction_world)  # R^T d
    theta = np.arccos(np.clip(local[:, 2], -1.0, 1.0))
    phi = np.arctan2(local[:, 1], local[:, 0])
    ct, st, cp, sp = np.cos(theta), np.sin(theta), np.cos(phi), np.sin(phi)
    theta_hat = np.stack([ct * cp, ct * sp, -st], axis=1)
    phi_hat = np.stack([-sp, cp, np.zeros_like(sp)], axis=1)
    field_local = components[0] * theta_hat + components[1] * phi_hat
    return np.einsum("pij,pj->pi", rotation, field_local)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _perpendicular(k: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """``e_⊥ = k × n / |k × n|`` ``[P, 3]``; at normal incidence any unit vector ⟂ k (both
    coefficients then give the same reflected field, so the choice does not matter)."""
    cross = np.cross(k, normal)
    norm = np.linalg.norm(cross, axis=1)
    degenerate = norm < 1e-12
    if np.any(degenerate):
        kd = k[degenerate]
        helper = np.where(np.abs(kd[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
        cross[degenerate] = np.cross(kd, helper)
        norm[degenerate] = np.linalg.norm(cross[degenerate], axis=1)
    return cross / norm[:, None]


def reflect_field(
    field: np.ndarray, k_in: np.ndarray, normal: np.ndarray, permittivity: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """One specular bounce: the reflected field ``[P, 3]`` (complex) and direction ``[P, 3]``.

    ``field`` ``[P, 3]`` the incident field (⟂ ``k_in``), ``k_in`` ``[P, 3]`` unit propagation
    directions, ``normal`` ``[P, 3]`` the faces' unit normals (either side), ``permittivity``
    ``[P]``.
    """
    cos_inc = np.abs(np.einsum("pd,pd->p", k_in, normal))
    gamma_te, gamma_tm = fresnel_coefficients(cos_inc, permittivity)
    k_out = k_in - 2.0 * np.einsum("pd,pd->p", k_in, normal)[:, None] * normal
    e_perp = _perpendicular(k_in, normal)
    e_par_in = np.cross(e_perp, k_in)
    e_par_out = np.cross(e_perp, k_out)
    a_te = np.einsum("pd,pd->p", field, e_perp)
    a_tm = np.einsum("pd,pd->p", field, e_par_in)
    out = (gamma_te * a_te)[:, None] * e_perp + (gamma_tm * a_tm)[:, None] * e_par_out
    return out, k_out


def polarimetric_gain_db(
    vertices_m: list[np.ndarray],
    normals: list[np.ndarray],
    permittivities: list[np.ndarray],
    r_tx: np.ndarray,
    r_rx: np.ndarray,
    tx_components: np.ndarray,
    rx_components: np.ndarray,
) -> np.ndarray:
    """``|f_rxᵀ Γ_m ⋯ Γ_1 e_tx|²`` [dB] of paths of one order ``m``, ``[P]``.

    Args:
        vertices_m: ``m + 2`` arrays ``[P, 3]``: anchor, the points of reflection, the receiver.
        normals: ``m`` arrays ``[P, 3]``, the unit normal of each bounce's face.
        permittivities: ``m`` arrays ``[P]`` (complex), each bounce's material.
        r_tx, r_rx: ``[P, 3, 3]`` body-to-world rotations of the anchor and of the receiver.
        tx_components, rx_components: ``[2]`` (c_θ, c_φ) of each antenna's polarization.
    """
    k = _unit(vertices_m[1] - vertices_m[0])
    field = antenna_field(k, r_tx, tx_components).astype(complex)
    for j, (normal, eps) in enumerate(zip(normals, permittivities, strict=True)):
        field, _ = reflect_field(field, k, normal, eps)
        k = _unit(vertices_m[j + 2] - vertices_m[j + 1])
    f_rx = antenna_field(-k, r_rx, rx_components)  # towards where the wave comes from
    amplitude = np.einsum("pd,pd->p", f_rx, field)
    return 20.0 * np.log10(np.maximum(np.abs(amplitude), 1e-12))
