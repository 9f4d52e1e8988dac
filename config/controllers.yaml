# Cascade controller parameter sets (ROS 2 params-file format). The paper's units: T_i and T_d in
# minutes, K_b in 1/min (K_b = 1/sqrt(T_i*T_d), the Astrom-Hagglund tracking time); the loader
# converts to seconds. C_T: air -> face reference; C_Dh / C_Dc: face reference -> duty.
/**:
  ros__parameters:
    controller_set: optimized
    cascade:
      sample_time_s: 1.0
      face_min_c: -15.0          # Table 5 / section 2.5 face limits ("15, 165 degC", sign lost)
      face_max_c: 165.0
      duty_max: 1.0
      hysteresis_c: 0.5          # section 2.5: heating/cooling hysteresis band (full width)
      min_dwell_s: 300.0         # shortest time between two polarity changes: each reversal
                                 # thermally cycles the TEC modules; 5 min < 0.2 tau_air
      switch_filter_s: 30.0      # low-pass of the switching signal (face_ref - neutral)
      neutral_face_c: 20.0       # face temperature at zero duty (ambient)
      max_measurement_age_s: 5.0 # older measurements are stale: zero duty and a fault flag
      air_filter_s: 20.0         # first-order filter on the air measurement before C_T: without
                                 # it, sensor noise through C_T's derivative (HF gain Kp/eta ~ 370)
                                 # makes the duty chatter and rectify into a warm bias (docs/controller.md)
    sets:
      # Table 8: final settings, hardware-refined from SIMC.
      optimized:
        C_T:  {kp: 21.97, ti_min: 8.02, td_min: 0.44, lambda: 0.38, mu: 0.00, eta: 0.06, kb_per_min: 0.60, nu: 0.55}
        C_Dh: {kp: 0.05,  ti_min: 6.81, td_min: 0.36, lambda: 0.73, mu: 0.09, eta: 0.04, kb_per_min: 1.30, nu: 0.55}
        C_Dc: {kp: 0.26,  ti_min: 7.22, td_min: 0.53, lambda: 0.69, mu: 0.17, eta: 0.06, kb_per_min: 0.96, nu: 0.58}
      # Table 6: initial settings from the Table 3 rules and the MDPM (Table 4).
      baseline-zn:
        C_T:  {kp: 50.61, ti_min: 2.34,  td_min: 0.59, lambda: 0.70, mu: 0.00, eta: 0.05, kb_per_min: 0.90, nu: 0.50}
        C_Dh: {kp: 0.09,  ti_min: 1.66,  td_min: 0.42, lambda: 0.70, mu: 0.00, eta: 0.05, kb_per_min: 1.32, nu: 0.50}
        C_Dc: {kp: 0.63,  ti_min: 2.00,  td_min: 0.50, lambda: 0.70, mu: 0.00, eta: 0.05, kb_per_min: 1.06, nu: 0.50}
      baseline-cc:
        C_T:  {kp: 56.69, ti_min: 2.83,  td_min: 0.42, lambda: 0.70, mu: 0.00, eta: 0.05, kb_per_min: 0.90, nu: 0.50}
        C_Dh: {kp: 0.10,  ti_min: 1.97,  td_min: 0.29, lambda: 0.70, mu: 0.00, eta: 0.05, kb_per_min: 1.32, nu: 0.50}
        C_Dc: {kp: 0.71,  ti_min: 2.41,  td_min: 0.36, lambda: 0.70, mu: 0.00, eta: 0.05, kb_per_min: 1.06, nu: 0.50}
      baseline-chr:
        C_T:  {kp: 25.31, ti_min: 26.85, td_min: 0.59, lambda: 0.70, mu: 0.00, eta: 0.05, kb_per_min: 0.90, nu: 0.50}
        C_Dh: {kp: 0.04,  ti_min: 8.84,  td_min: 0.42, lambda: 0.70, mu: 0.00, eta: 0.05, kb_per_min: 1.32, nu: 0.50}
        C_Dc: {kp: 0.31,  ti_min: 18.17, td_min: 0.50, lambda: 0.70, mu: 0.00, eta: 0.05, kb_per_min: 1.06, nu: 0.50}
      baseline-amigo:
        C_T:  {kp: 19.35, ti_min: 6.66,  td_min: 0.58, lambda: 0.70, mu: 0.00, eta: 0.05, kb_per_min: 0.90, nu: 0.50}
        C_Dh: {kp: 0.03,  ti_min: 3.59,  td_min: 0.41, lambda: 0.70, mu: 0.00, eta: 0.05, kb_per_min: 1.32, nu: 0.50}
        C_Dc: {kp: 0.24,  ti_min: 5.30,  td_min: 0.49, lambda: 0.70, mu: 0.00, eta: 0.05, kb_per_min: 1.06, nu: 0.50}
      baseline-simc:
        C_T:  {kp: 21.55, ti_min: 9.36,  td_min: 0.57, lambda: 0.70, mu: 0.00, eta: 0.05, kb_per_min: 0.90, nu: 0.50}
        C_Dh: {kp: 0.04,  ti_min: 6.64,  td_min: 0.39, lambda: 0.70, mu: 0.00, eta: 0.05, kb_per_min: 1.32, nu: 0.50}
        C_Dc: {kp: 0.27,  ti_min: 8.00,  td_min: 0.48, lambda: 0.70, mu: 0.00, eta: 0.05, kb_per_min: 1.06, nu: 0.50}
      baseline-mdpm:
        C_T:  {kp: 32.72, ti_min: 4.08,  td_min: 0.30, lambda: 0.45, mu: 0.66, eta: 0.05, kb_per_min: 0.90, nu: 0.50}
        C_Dh: {kp: 0.06,  ti_min: 2.68,  td_min: 0.21, lambda: 0.47, mu: 0.70, eta: 0.05, kb_per_min: 1.32, nu: 0.50}
        C_Dc: {kp: 0.41,  ti_min: 3.42,  td_min: 0.26, lambda: 0.45, mu: 0.67, eta: 0.05, kb_per_min: 1.06, nu: 0.50}
