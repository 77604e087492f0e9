"""Typed schema of a scenario file (TOML), validated once at the edge.

Every quantity carries its unit in its key. Angles may be written in degrees (``_deg``) or radians
(``_rad``), times in nanoseconds (``_ns``) or seconds (``_s``), frequencies in ``_ghz``/``_mhz``/
``_hz``; :mod:`fgslam.scenario.units` converts them to the SI/radian keys used below before
validation. ``docs/scenarios.md`` documents every key.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    NonNegativeFloat,
    PositiveFloat,
    field_validator,
    model_validator,
)

from fgslam.values import is_integer

Vec = list[float]


class Strict(BaseModel):
    """Every model of the schema: no unknown key; a value of the key's own type, never coerced
    (``"0.1"`` is no number, ``2.0`` no integer); every float finite. The loader checks every
    number of the file for finiteness before (:func:`fgslam.values.check_finite_tree`)."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


ItuMaterial = Literal[
    "concrete",
    "brick",
    "plasterboard",
    "wood",
    "glass",
    "ceiling_board",
    "chipboard",
    "floorboard",
    "metal",
]


class MaterialCfg(Strict):
    #: ITU-R P.2040 material whose permittivity follows the carrier frequency.
    itu: ItuMaterial | None = None
    #: Complex relative permittivity as [ε', ε''] with ε = ε' − jε'' (ε'' ≥ 0 for a lossy medium).
    permittivity: tuple[PositiveFloat, NonNegativeFloat] | None = None
    #: Fixed reflection loss per bounce [dB], used by the ``fixed`` reflection model.
    loss_db: NonNegativeFloat | None = None

    @field_validator("permittivity", mode="before")
    @classmethod
    def _pair(cls, value: object) -> object:
        return tuple(value) if isinstance(value, list) else value  # TOML has arrays, no tuples

    @model_validator(mode="after")
    def _one_model(self) -> MaterialCfg:
        if self.permittivity is None and self.loss_db is None and self.itu is None:
            raise ValueError("a material needs 'itu', 'permittivity' or 'loss_db'")
        if self.permittivity is not None and self.itu is not None:
            raise ValueError("give 'itu' or 'permittivity', not both")
        return self


class RoomCfg(Strict):
    #: Axis-aligned room: [x, y] in 2D, [x, y, z] in 3D, from ``origin_m``.
    size_m: list[PositiveFloat] | None = None
    origin_m: Vec | None = None
    #: Any simple polygon footprint [[x, y], ...] instead of ``size_m`` (3D: with ``height_m``).
    vertices_m: list[Vec] | None = None
    height_m: PositiveFloat | None = None
    material: str = "concrete"
    floor_material: str | None = None
    ceiling_material: str | None = None
    floor: bool = True
    ceiling: bool = True

    @model_validator(mode="after")
    def _shape(self) -> RoomCfg:
        if (self.size_m is None) == (self.vertices_m is None):
            raise ValueError("give exactly one of 'size_m' or 'vertices_m'")
        return self


class _ObstacleBase(Strict):
    name: str
    material: str = "concrete"


#: Which caps a 3D prism or box has: both (a solid), none (an open shell of side walls, e.g. four
#: walls around a space), or only the ``bottom`` or the ``top``. Without both it is no solid: its
#: faces reflect on both sides and a receiver may be inside it.
Caps = bool | Literal["bottom", "top"]


class PolygonObstacle(_ObstacleBase):
    """2D polygon (convex or concave); in 3D a vertical prism over it from z_min_m to z_max_m."""

    kind: Literal["polygon"]
    vertices_m: list[Vec]
    z_min_m: float | None = None
    z_max_m: float | None = None
    caps: Caps = True


class RegularPolygonObstacle(_ObstacleBase):
    """Regular polygon (triangle, square, hexagon, ...); in 3D a vertical prism."""

    kind: Literal["regular_polygon"]
    center_m: Vec
    radius_m: PositiveFloat
    sides: Annotated[int, Field(ge=3, le=64)]
    rotation_rad: float = 0.0
    z_min_m: float | None = None
    z_max_m: float | None = None
    caps: Caps = True


class BoxObstacle(_ObstacleBase):
    """Axis-aligned box (a rectangle in 2D)."""

    kind: Literal["box"]
    min_m: Vec
    max_m: Vec
    caps: Caps = True


class WallObstacle(_ObstacleBase):
    """A free-standing two-sided reflector: a segment [[x, y], [x, y]] in 2D, a polygon in 3D."""

    kind: Literal["wall"]
    vertices_m: list[Vec]


class PolyhedronObstacle(_ObstacleBase):
    """3D polyhedron given by its planar faces, each a list of [x, y, z] vertices."""

    kind: Literal["polyhedron"]
    faces_m: list[list[Vec]]
    #: ``false``: an open surface of any faces (no solid; two-sided; at least one face).
    closed: bool = True


ObstacleCfg = Annotated[
    PolygonObstacle | RegularPolygonObstacle | BoxObstacle | WallObstacle | PolyhedronObstacle,
    Field(discriminator="kind"),
]


class ScattererCfg(Strict):
    """A point scatterer (furniture, a person): one bounce anchor → point → receiver, off no wall.

    Its power is the bistatic radar equation with ``rcs_dbsm``, or the path-loss model over the
    two legs' length less ``loss_db``; give exactly one.
    """

    position_m: Vec
    name: str = ""
    #: Bistatic radar cross-section [dB relative to 1 m²].
    rcs_dbsm: float | None = None
    #: Loss [dB] relative to the path-loss model over the unfolded length.
    loss_db: NonNegativeFloat | None = None

    @model_validator(mode="after")
    def _one_power_model(self) -> ScattererCfg:
        if (self.rcs_dbsm is None) == (self.loss_db is None):
            raise ValueError("a scatterer needs exactly one of 'rcs_dbsm' or 'loss_db'")
        return self


class SceneCfg(Strict):
    room: RoomCfg | None = None
    obstacles: list[ObstacleCfg] = []
    #: Point scatterers; none by default.
    scatterers: list[ScattererCfg] = []


class AnchorCfg(Strict):
    id: Annotated[int, Field(ge=0)]
    position_m: Vec
    yaw_rad: float = 0.0
    pitch_rad: float = 0.0
    roll_rad: float = 0.0


class AnchorLayoutCfg(Strict):
    """``count`` anchors spread evenly along the room boundary, ``inset_m`` inside it."""

    kind: Literal["perimeter"] = "perimeter"
    count: Annotated[int, Field(ge=1, le=1000)]
    inset_m: PositiveFloat = 0.2
    height_m: float | None = None  # 3D


class TrajBase(Strict):
    #: Receiver heading: along the direction of motion, fixed, random per snapshot, or ``turning``:
    #: a random walk from ``yaw_rad`` with steps of ``yaw_step_std_rad`` (a slowly turning heading).
    orientation: Literal["along", "fixed", "random", "turning"] = "along"
    yaw_rad: float = 0.0
    yaw_step_std_rad: NonNegativeFloat = 0.05
    #: Whether the written data states the receiver's first position (``initial_position``).
    start_known: bool = True
    pitch_rad: float = 0.0
    roll_rad: float = 0.0


class WaypointsTraj(TrajBase):
    kind: Literal["waypoints"]
    waypoints_m: list[Vec]
    speed_m_s: PositiveFloat
    rate_hz: PositiveFloat
    loop: bool = False


class CircleTraj(TrajBase):
    kind: Literal["circle"]
    center_m: Vec
    radius_m: PositiveFloat
    speed_m_s: PositiveFloat
    rate_hz: PositiveFloat
    laps: PositiveFloat = 1.0


class LawnmowerTraj(TrajBase):
    kind: Literal["lawnmower"]
    min_m: Vec
    max_m: Vec
    spacing_m: PositiveFloat
    speed_m_s: PositiveFloat
    rate_hz: PositiveFloat
    z_m: float | None = None


class RandomWalkTraj(TrajBase):
    kind: Literal["random_walk"]
    start_m: Vec
    steps: Annotated[int, Field(ge=1, le=10_000_000)]
    step_std_m: PositiveFloat
    rate_hz: PositiveFloat = 1.0
    margin_m: NonNegativeFloat = 0.2


class PointsTraj(TrajBase):
    kind: Literal["points"]
    points_m: list[Vec]
    rate_hz: PositiveFloat = 1.0


class UniformTraj(TrajBase):
    """Independent receiver positions drawn uniformly in the free space (Monte-Carlo snapshots)."""

    kind: Literal["uniform"]
    count: Annotated[int, Field(ge=1, le=10_000_000)]
    rate_hz: PositiveFloat = 1.0
    margin_m: NonNegativeFloat = 0.2
    z_m: float | None = None


TrajectoryCfg = Annotated[
    WaypointsTraj | CircleTraj | LawnmowerTraj | RandomWalkTraj | PointsTraj | UniformTraj,
    Field(discriminator="kind"),
]


class PathLossCfg(Strict):
    #: ``free_space``: Friis on the unfolded length; ``log_distance``: eq. 2.24 / 3.27.
    model: Literal["free_space", "log_distance"] = "free_space"
    exponent: PositiveFloat = 2.0
    ref_power_dbm: float | None = None  # P0 at d0 (log_distance); default: free space at d0
    ref_distance_m: PositiveFloat = 1.0


class ReflectionCfg(Strict):
    #: ``fresnel``: |Γ|² from the material's permittivity; ``fixed``: the material's loss_db.
    model: Literal["fresnel", "fixed", "none"] = "fresnel"
    #: The one-polarization model: every face's field taken as TE (or TM). Unset (the default),
    #: ``fresnel`` splits the field into TE and TM at every bounce from the geometry and the
    #: antennas' ``radio.polarization`` (in 2D, vertical walls: ``V`` is TE, ``H`` TM).
    polarization: Literal["te", "tm"] | None = None


#: An antenna's linear polarization: ``V`` (along θ̂ of its own frame), ``H`` (along φ̂), or the
#: pair [c_θ, c_φ] (normalized; [1, 1] is a 45° slant).
Polarization = Literal["V", "H"] | tuple[float, float]


def _polarization_pair(value: object) -> object:
    """A TOML array as the pair, checked for a non-zero length."""
    if isinstance(value, list):
        if len(value) == 2 and all(
            isinstance(x, int | float) and not isinstance(x, bool) for x in value
        ):
            if not any(value):
                raise ValueError("the pair [c_theta, c_phi] must not be [0, 0]")
            return (float(value[0]), float(value[1]))
        raise ValueError("expected 'V', 'H' or a pair [c_theta, c_phi] of numbers")
    return value


class PatternCfg(Strict):
    #: ``gaussian``: exp(−θ²/2s²) in power (section 2.3.3.1); ``hpbw``: −12(θ/HPBW)² dB with a
    #: floor (section 4.6.1); θ is the angle off the boresight, or off the LoS direction when
    #: ``steer = "los"`` (the thesis' receiver array steered at θ0).
    kind: Literal["isotropic", "gaussian", "hpbw"] = "isotropic"
    s_rad: PositiveFloat = 0.1
    hpbw_rad: PositiveFloat = 1.0471975511965976
    floor_db: float = Field(default=-30.0, le=0.0)
    steer: Literal["boresight", "los"] = "boresight"
    gain_dbi: float = 0.0


class ClockCfg(Strict):
    """Receiver clock offset per snapshot: b_0 ~ N(0, initial_std_s²), b_k = b_(k-1) + N(0, rw²)."""

    initial_std_s: NonNegativeFloat = 0.0
    random_walk_std_s: NonNegativeFloat = 0.0


class NoiseDistributionCfg(Strict):
    """The law of a noise draw whose standard deviation a ``*_std`` key states.

    ``gaussian``; ``student_t`` with ``dof`` degrees of freedom, scaled to that standard deviation;
    ``mixture``: Gaussian with that standard deviation, but with probability
    ``outlier_probability`` Gaussian with ``outlier_scale`` times it (contaminated measurements,
    thesis section 5.3). The estimators are told only the stated standard deviation.
    """

    kind: Literal["gaussian", "student_t", "mixture"] = "gaussian"
    dof: Annotated[float, Field(gt=2.0)] = 3.0
    outlier_probability: Annotated[float, Field(ge=0.0, le=1.0)] = 0.1
    outlier_scale: PositiveFloat = 10.0


class NoiseCfg(Strict):
    aoa_std_rad: NonNegativeFloat = 0.0
    aod_std_rad: NonNegativeFloat = 0.0
    toa_std_s: NonNegativeFloat = 0.0
    #: Log-normal shadowing of every path's power [dB] (eq. 2.24's n_i).
    power_std_db: NonNegativeFloat = 0.0
    #: Constant biases added to every path (section 5.2.4).
    aoa_bias_rad: float = 0.0
    toa_bias_s: float = 0.0
    clock: ClockCfg | None = None
    #: The law of the angle and ToA noise (power shadowing stays log-normal).
    distribution: NoiseDistributionCfg = NoiseDistributionCfg()


class DetectionCfg(Strict):
    #: False-alarm probability of eq. 4.2.
    pfa: Annotated[float, Field(gt=0.0, lt=1.0)] = 1e-3
    #: N_p of eq. 4.2.
    n_samples: Annotated[int, Field(ge=1)] = 1
    #: Overrides the threshold of eq. 4.2 when given [dBm]; "none" disables the threshold.
    threshold_dbm: float | Literal["none"] | None = None
    #: Probability that a path above the threshold is detected.
    probability: Annotated[float, Field(ge=0.0, le=1.0)] = 1.0


Probability = Annotated[float, Field(ge=0.0, le=1.0)]


class ClutterCfg(Strict):
    """False paths: Poisson number per anchor and snapshot.

    ``uniform``: uniform in delay (up to ``max_delay_s``), direction and power (``power_span_db``
    above the threshold). ``like_paths``: like the snapshot's real detected paths — delays uniform
    in the span of their delays, powers uniform in the span of their powers, and with probability
    ``near_path_probability`` the angles of one of them perturbed by ``angle_spread_rad``
    (Gaussian), otherwise uniform directions. A snapshot without real paths falls back to uniform.
    """

    mean_per_anchor: NonNegativeFloat = 0.0
    max_delay_s: PositiveFloat = 200e-9
    power_span_db: PositiveFloat = 10.0
    kind: Literal["uniform", "like_paths"] = "uniform"
    near_path_probability: Probability = 0.5
    angle_spread_rad: NonNegativeFloat = 0.17453292519943295


class DiffuseCfg(Strict):
    """Diffuse components near each specular path (LoS and wall bounces), labelled ``-3``.

    With ``probability`` per specular path, 1..``max_count`` (uniform) extra paths, each delayed
    by an exponential excess delay of mean ``excess_delay_mean_s``, its four angles perturbed by
    Gaussian ``angle_spread_rad``, its power ``power_offset_db`` below the specular path's
    noise-free power with Gaussian spread ``power_spread_db``; then measured, thresholded and
    missed like any path.
    """

    probability: Probability = 0.0
    max_count: Annotated[int, Field(ge=1, le=100)] = 1
    excess_delay_mean_s: PositiveFloat = 2e-9
    angle_spread_rad: NonNegativeFloat = 0.08726646259971647
    power_offset_db: NonNegativeFloat = 10.0
    power_spread_db: NonNegativeFloat = 3.0


class BlockageCfg(Strict):
    """LoS blockage: each anchor's LoS is absent from the data while its link is blocked.

    The first ``blocked_first`` snapshots are blocked; after them a two-state Markov chain
    (Gilbert–Elliott) with geometric sojourns of mean ``mean_blocked_snapshots`` (0: no random
    blockage) and ``mean_clear_snapshots``, started in the clear state.
    """

    blocked_first: Annotated[int, Field(ge=0)] = 0
    mean_blocked_snapshots: NonNegativeFloat = 0.0
    mean_clear_snapshots: Annotated[float, Field(ge=1.0)] = 20.0

    @field_validator("mean_blocked_snapshots")
    @classmethod
    def _off_or_at_least_one(cls, value: float) -> float:
        if 0.0 < value < 1.0:
            raise ValueError("must be 0 (no random blockage) or at least 1 snapshot")
        return value


MeasurementKind = Literal["toa", "aoa", "aod", "power"]


class RadioCfg(Strict):
    carrier_hz: PositiveFloat = 28e9
    bandwidth_hz: PositiveFloat = 400e6
    tx_power_dbm: float = 20.0
    noise_figure_db: NonNegativeFloat = 7.0
    path_loss: PathLossCfg = PathLossCfg()
    reflection: ReflectionCfg = ReflectionCfg()
    #: The anchors' (transmit) polarization, in each antenna's own frame (it tilts with the
    #: antenna); ``rx_polarization`` the receiver's, the same unless given.
    polarization: Polarization = "V"
    rx_polarization: Polarization | None = None
    rx_pattern: PatternCfg = PatternCfg()
    tx_pattern: PatternCfg = PatternCfg()
    noise: NoiseCfg = NoiseCfg()
    detection: DetectionCfg = DetectionCfg()
    clutter: ClutterCfg = ClutterCfg()
    diffuse: DiffuseCfg = DiffuseCfg()
    blockage: BlockageCfg = BlockageCfg()
    #: Which quantities each path reports; the others are written as missing.
    measure: list[MeasurementKind] = ["toa", "aoa", "aod", "power"]

    @field_validator("polarization", "rx_polarization", mode="before")
    @classmethod
    def _pair(cls, value: object) -> object:
        return _polarization_pair(value)

    @model_validator(mode="after")
    def _one_polarization_model(self) -> RadioCfg:
        given = {"polarization", "rx_polarization"} & self.model_fields_set
        if given and self.reflection.polarization is not None:
            raise ValueError(
                f"give '{sorted(given)[0]}' (polarimetric) or 'reflection.polarization' "
                "(one polarization for every face), not both"
            )
        return self


class OdometryCfg(Strict):
    enabled: bool = False
    position_std_m: NonNegativeFloat = 0.01
    yaw_std_rad: NonNegativeFloat = 0.005
    #: The law of the odometry noise (the filters' process noise).
    distribution: NoiseDistributionCfg = NoiseDistributionCfg()


class ScenarioCfg(Strict):
    name: str
    description: str = ""
    dimension: Literal[2, 3]
    seed: Annotated[int, Field(ge=0)] = 0
    #: The thesis' μ_max: paths of more than two bounces are below the noise at mmWave (2.3.2).
    max_order: Annotated[int, Field(ge=0, le=2)] = 2
    scene: SceneCfg
    materials: dict[str, MaterialCfg] = {}
    anchors: list[AnchorCfg] = []
    anchor_layout: AnchorLayoutCfg | None = None
    trajectory: TrajectoryCfg
    radio: RadioCfg = RadioCfg()
    odometry: OdometryCfg = OdometryCfg()

    @field_validator("dimension", mode="before")
    @classmethod
    def _integer_dimension(cls, value: object) -> object:
        if not is_integer(value):  # a Literal takes 2.0 as 2 even when strict
            raise ValueError("must be the integer 2 or 3")
        return value

    @model_validator(mode="after")
    def _some_anchor(self) -> ScenarioCfg:
        if not self.anchors and self.anchor_layout is None:
            raise ValueError("the scenario needs 'anchors' or an 'anchor_layout'")
        return self
