# Identified FOPDT models of the chamber, Table 5 of Garrido-Lopez et al. (Sensors 2025, 25, 6689),
# in the paper's units: gain, time constant and dead time in minutes.
# G_T : face -> air (degC/degC). G_Dh / G_Dc: duty -> face, degC of face per unit duty, measured
# from the D = 0 (ambient) steady state (docs/models.md).
/**:
  ros__parameters:
    models:
      G_T:  {gain: 0.5441, tau_min: 26.85, dead_time_min: 1.17}
      G_Dh: {gain: 144.93, tau_min: 8.84, dead_time_min: 0.83}
      G_Dc: {gain: 34.67, tau_min: 18.17, dead_time_min: 1.00}
