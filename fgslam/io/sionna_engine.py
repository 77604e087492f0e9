"""``fgslam simulate --engine sionna``: a scenario's room and obstacles ray-traced by Sionna RT.

Every fgslam face becomes one Sionna scene object (a triangle fan, so a face id is an object id),
with the ITU material of the same name (or the scenario's permittivity); one transmitter per
anchor, one receiver per snapshot, isotropic antennas of the scenario's polarization (``V`` or
``H``; its patterns are applied on top, as the image method does), specular reflections only, LoS
on, depth = ``max_order``. The result
replaces the image method's paths in :func:`fgslam.sim.channel.simulate`, so fgslam's noise,
detection and clutter are drawn on top exactly as for the image method.

Sionna RT runs on the CPU through Dr.Jit's LLVM backend: sionna-rt 2.2 needs LLVM ≥ 16 (Debian's
``libllvm19``; 14 and 15 crash). When ``DRJIT_LIBLLVM_PATH`` is unset, the library is looked for
where Debian installs it.
"""

from __future__ import annotations

import glob
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from fgslam.errors import SimulationError
from fgslam.io.sionna import SionnaArrays, sionna_rows, virtual_anchors
from fgslam.scenario.load import Scenario
from fgslam.scenario.scene import EPS0_F_M, ITU_MATERIALS
from fgslam.sim.channel import GeometricPaths, NoiseFreePaths
from fgslam.sim.frames import pattern, unit
from fgslam.types import PlaneTable, Trajectory, rotation_in_dimension

#: Where Debian's ``libllvm19`` puts the library (``dpkg -L libllvm19``).
LLVM_GLOBS = ("/usr/lib/*/libLLVM-19.so", "/usr/lib/llvm-19/lib/libLLVM*.so*")
INSTALL_HINT = (
    "install the extra: pip install 'fgslam[sionna]' (sionna-rt>=2.2); it runs on LLVM >= 16: on "
    "Debian apt-get install libllvm19 and set DRJIT_LIBLLVM_PATH to its libLLVM-19.so (make sionna)"
)
#: Rays shot per transmitter to find the candidate chains of faces (each chain is then solved
#: exactly by the image method); Sionna's default.
SAMPLES_PER_SRC = 1_000_000


class SionnaUnavailableError(SimulationError):
    """Sionna RT (or the LLVM it runs on) is not installed."""


def _find_llvm() -> str | None:
    for pattern_ in LLVM_GLOBS:
        hits = sorted(glob.glob(pattern_))
        if hits:
            return hits[0]
    return None


def import_sionna():
    """``sionna.rt`` on the CPU (LLVM); :class:`SionnaUnavailableError` when it cannot load."""
    if not os.environ.get("DRJIT_LIBLLVM_PATH"):
        found = _find_llvm()
        if found:
            os.environ["DRJIT_LIBLLVM_PATH"] = found
    try:
        import mitsuba as mi

        mi.set_variant("llvm_ad_mono_polarized")
        import sionna.rt as rt
    except ImportError as exc:
        raise SionnaUnavailableError(f"Sionna RT is not available ({exc}): {INSTALL_HINT}") from exc
    except Exception as exc:  # Dr.Jit raises plain exceptions when LLVM is missing or too old
        raise SionnaUnavailableError(f"Sionna RT cannot start ({exc}): {INSTALL_HINT}") from exc
    return rt


def _fan(vertices_m: np.ndarray, normal: np.ndarray, name: str) -> np.ndarray:
    """Triangles ``[V-2, 3]`` (vertex indices) of a convex polygon, wound along ``normal``."""
    v = np.asarray(vertices_m, dtype=float)
    tri = np.array([[0, i, i + 1] for i in range(1, v.shape[0] - 1)])
    cross = np.cross(v[tri[:, 1]] - v[tri[:, 0]], v[tri[:, 2]] - v[tri[:, 0]]) @ normal
    if np.any(cross <= 0) and np.any(cross >= 0):
        raise SimulationError(f"{name}: the Sionna engine takes convex faces only")
    return tri if np.all(cross > 0) else tri[:, ::-1]


def _write_ply(path: Path, vertices_m: np.ndarray, triangles: np.ndarray) -> None:
    """A binary little-endian PLY mesh (float32 x y z; uchar-counted int32 faces)."""
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        f"element vertex {vertices_m.shape[0]}\nproperty float x\nproperty float y\n"
        f"property float z\nelement face {triangles.shape[0]}\n"
        "property list uchar int vertex_indices\nend_header\n"
    )
    faces = np.zeros(triangles.shape[0], dtype=[("n", "u1"), ("i", "<i4", (3,))])
    faces["n"], faces["i"] = 3, triangles
    with path.open("wb") as fh:
        fh.write(header.encode("ascii"))
        fh.write(np.asarray(vertices_m, dtype="<f4").tobytes())
        fh.write(faces.tobytes())


def _material(rt, scenario: Scenario, name: str):
    """Sionna's ITU material of the same name, else one of the scenario's permittivity."""
    if name in ITU_MATERIALS:
        return rt.ITURadioMaterial(f"fgslam-{name}", name, thickness=THICKNESS_M)
    perm = scenario.scene.materials[name].permittivity
    if perm is None:
        raise SimulationError(
            f"materials.{name}: the Sionna engine needs an ITU name or a permittivity"
        )
    omega = 2.0 * np.pi * scenario.cfg.radio.carrier_hz
    return rt.RadioMaterial(
        f"fgslam-{name}",
        relative_permittivity=float(perm.real),
        conductivity=float(-perm.imag * omega * EPS0_F_M),
        thickness=THICKNESS_M,
    )


#: Slab thickness of every material [m]: thick enough that a lossy wall acts as the half-space
#: of fgslam's Fresnel model (Sionna 2 reflects off a slab of this thickness).
THICKNESS_M = 0.1


def build_scene(rt, scenario: Scenario, folder: Path):
    """The Sionna scene of a scenario's faces, and Sionna object id → fgslam face id."""
    scene = rt.load_scene(None, merge_shapes=False)
    scene.frequency = scenario.cfg.radio.carrier_hz
    materials = {}
    objects = []
    for face in scenario.scene.faces.faces:
        tri = _fan(face.vertices_m, face.normal, face.object_name)
        ply = folder / f"face-{face.id}.ply"
        _write_ply(ply, face.vertices_m, tri)
        if face.material not in materials:
            materials[face.material] = _material(rt, scenario, face.material)
        objects.append(
            rt.SceneObject(
                fname=str(ply), name=f"face-{face.id}", radio_material=materials[face.material]
            )
        )
    scene.edit(add=objects)
    object_faces = {
        int(scene.objects[f"face-{f.id}"].object_id): f.id for f in scenario.scene.faces.faces
    }
    return scene, object_faces


def antenna_polarizations(scenario: Scenario) -> tuple[str, str]:
    """The anchors' and the receiver's polarization as Sionna RT names them ("V" or "H")."""
    radio = scenario.cfg.radio
    given = {"radio.polarization": radio.polarization}
    given["radio.rx_polarization"] = radio.rx_polarization or radio.polarization
    for key, value in given.items():
        if value not in ("V", "H"):
            raise SimulationError(
                f'{scenario.source}: {key} = {list(value)}; --engine sionna takes "V" or "H" '
                "(Sionna RT's arrays have no other single linear polarization)"
            )
    return given["radio.polarization"], given["radio.rx_polarization"]


def trace_arrays(
    scenario: Scenario, seed: int | None = None
) -> tuple[SionnaArrays, dict[int, int]]:
    """Sionna RT's paths of every (anchor, snapshot) of a 3D scenario, as arrays."""
    if scenario.cfg.dimension != 3:
        raise SimulationError(
            f"{scenario.source}: dimension = {scenario.cfg.dimension}; "
            "--engine sionna traces 3D scenarios only (dimension = 3)"
        )
    tx_pol, rx_pol = antenna_polarizations(scenario)
    rt = import_sionna()
    traj = scenario.trajectory
    with tempfile.TemporaryDirectory(prefix="fgslam-sionna-") as tmp:
        scene, object_faces = build_scene(rt, scenario, Path(tmp))
        scene.tx_array, scene.rx_array = (
            rt.PlanarArray(num_rows=1, num_cols=1, pattern="iso", polarization=pol)
            for pol in (tx_pol, rx_pol)
        )
        for a in scenario.scene.anchors:
            scene.add(
                rt.Transmitter(
                    f"anchor-{a.id}",
                    position=[float(x) for x in a.position_m],
                    orientation=[float(x) for x in a.ypr_rad],
                )
            )
        for k in range(len(traj)):
            scene.add(
                rt.Receiver(
                    f"rx-{k}",
                    position=[float(x) for x in traj.positions_m[k]],
                    orientation=[float(x) for x in traj.ypr_rad[k]],
                )
            )
        paths = rt.PathSolver()(
            scene,
            max_depth=scenario.cfg.max_order,
            samples_per_src=SAMPLES_PER_SRC,
            synthetic_array=True,
            los=True,
            specular_reflection=True,
            diffuse_reflection=False,
            refraction=False,
            seed=scenario.cfg.seed if seed is None else seed,
        )
        arrays = SionnaArrays.from_paths(paths)
    return arrays, object_faces


def sionna_tracer(
    scenario: Scenario, progress: bool = False
) -> tuple[GeometricPaths, NoiseFreePaths]:
    """The :data:`fgslam.sim.channel.Tracer` of Sionna RT (paths and noise-free observables)."""
    t0 = time.perf_counter()
    arrays, object_faces = trace_arrays(scenario)
    if progress:
        print(f"sionna: traced in {time.perf_counter() - t0:.2f} s")
    return tracer_output(scenario, arrays, object_faces)


def tracer_output(
    scenario: Scenario, arrays: SionnaArrays, object_faces: dict[int, int]
) -> tuple[GeometricPaths, NoiseFreePaths]:
    """Sionna's arrays as the image method's :class:`GeometricPaths` and observables."""
    scene, traj, radio = scenario.scene, scenario.trajectory, scenario.cfg.radio
    faces = scene.faces
    planes = PlaneTable(faces.ids.copy(), faces.normals.copy(), faces.offsets.copy())
    t = Trajectory(traj.times_s, traj.positions_m, traj.ypr_rad)
    rows = sionna_rows(arrays, list(scene.anchors), t, object_faces)
    if np.any(rows.order < 0):
        raise SimulationError("Sionna returned a path that is not specular")
    vat, image, va_path = virtual_anchors(rows, list(scene.anchors), t, planes)
    rx = traj.positions_m[rows.snapshot]
    anchor_pos = np.stack([scene.anchor(int(i)).position_m for i in rows.anchor])
    prev = np.stack([anchor_pos, rows.por_m[:, 0]], axis=1)  # each bounce's incoming leg start
    normals = np.full(rows.por_m.shape, np.nan)
    for j in range(2):
        on = rows.faces[:, j] >= 0
        normals[on, j] = faces.normals[[faces.index(int(f)) for f in rows.faces[on, j]]]
    cos = np.abs(np.einsum("pjd,pjd->pj", unit(rows.por_m - prev), normals))
    geo = GeometricPaths(
        snapshot=rows.snapshot,
        anchor=rows.anchor,
        image=image,
        order=rows.order,
        faces=rows.faces,
        virtual_anchor_m=va_path,
        por_m=rows.por_m,
        cos_incidence=cos,
        virtual_anchors=vat,
    )
    r_rx = rotation_in_dimension(traj.ypr_rad[rows.snapshot], 3)
    r_tx = np.stack([scene.anchor(int(i)).rotation for i in rows.anchor])
    first = np.where((rows.order > 0)[:, None], rows.por_m[:, 0], rx)
    depart, arrive = unit(first - anchor_pos), rows.arrival_world
    los_rx = unit(anchor_pos - rx)
    power = radio.tx_power_dbm + rows.gain_db
    power += pattern(radio.rx_pattern, arrive, r_rx[:, :, 0], los_rx)
    power += pattern(radio.tx_pattern, depart, r_tx[:, :, 0], -los_rx)
    clean = NoiseFreePaths(
        geo, rows.toa_s, rows.aoa_az_rad, rows.aoa_el_rad, rows.aod_az_rad, rows.aod_el_rad, power
    )
    return geo, clean


def match_paths(
    geo_a: GeometricPaths, geo_b: GeometricPaths
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Rows of the paths two tracers share, by (snapshot, anchor, order, faces), and the rows
    each has alone: ``(rows_a, rows_b, only_a, only_b)``."""

    def keys(g: GeometricPaths) -> list[tuple[int, ...]]:
        return [
            (int(s), int(a), int(o), int(f[0]), int(f[1]))
            for s, a, o, f in zip(g.snapshot, g.anchor, g.order, g.faces, strict=True)
        ]

    ka, kb = keys(geo_a), keys(geo_b)
    where_b = {k: i for i, k in enumerate(kb)}
    both = [(i, where_b[k]) for i, k in enumerate(ka) if k in where_b]
    rows_a = np.array([i for i, _ in both], dtype=np.int64)
    rows_b = np.array([j for _, j in both], dtype=np.int64)
    only_a = np.setdiff1d(np.arange(len(ka)), rows_a)
    only_b = np.setdiff1d(np.arange(len(kb)), rows_b)
    return rows_a, rows_b, only_a, only_b
