"""Physical constants used across fgslam."""

#: Speed of light in vacuum [m/s].
SPEED_OF_LIGHT_M_S: float = 299_792_458.0

#: Thermal noise power spectral density at 290 K [dBm/Hz] (thesis eq. 4.2).
THERMAL_NOISE_DBM_HZ: float = -174.0
