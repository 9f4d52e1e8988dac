# Nominal nonlinear chamber plant (SPEC.md sections 2-3, eqs 1-16), the empty chamber of the
# paper's identification experiment at 20 degC ambient. Units are in the key names.
/**:
  ros__parameters:
    plant:
      module:                    # Table 1, TEC1-12708; R, K, S follow from eqs (9)-(11)
        v_max_v: 15.4
        i_max_a: 8.5
        dt_max_k: 66.0
        t_h0_k: 298.0
        cells: 8                 # N_c, eq. (13)
        v_cc_v: 12.0             # eq. (16): V_cell = V_CC * D (two in series on 24 V)
      thermal:
        # Face -> air resistance and wall conductance from Table 2. At each operating point the
        # steady state of eqs (12)-(13) gives R_theta = (T_cell - T_in) / (N_c q_cell) and
        # AU = N_c q_cell / (T_in - T_amb), with q_cell of eq. (14) at the Table 2 current:
        #   heat  D = +0.5: I = 2.3739 A, N_c q = 52.954 W -> R_theta 0.17260 K/W, AU 1.25572 W/K
        #   cool  D = -0.5: I = 2.9118 A, N_c q = -34.723 W -> R_theta 0.18662 K/W, AU 1.15169 W/K
        # One constant pair cannot meet both points (the heating point needs a 7.5 % lower
        # R_theta and a 9 % higher AU), so both are linear in their film temperature: the face
        # film (T_cell + T_in)/2 for R_theta (66.74 / -13.39 degC: forced convection improves as
        # air conductivity rises), the wall (T_in + T_amb)/2 for AU (41.09 / 4.93 degC: EPS
        # conductivity rises ~0.25 %/K). Both lines pass through the two points exactly.
        r_theta_k_per_w: 0.180782       # at a 20 degC film
        r_theta_slope_per_k: -1.74970e-4
        au_w_per_k: 1.195059            # at a 20 degC wall
        au_slope_per_k: 2.876886e-3
        # Effective heat capacities, calibrated so that the paper's identification experiment
        # (duty -1 -> +1 and +1 -> -1, fits of tuning/identification.py) gives Table 5's time
        # constants: tau_air 26.74 min (26.85), tau_heat 11.23 (8.84), tau_cool 12.97 (18.17);
        # one capacity cannot give the paper's 2:1 heating/cooling ratio, whose cause the paper
        # does not state: this value splits the error (+27 % / -29 %). C_a stands for air, fan,
        # diffuser and the inner wall layers (SPEC 3: rho V C_p is the whole effective capacity);
        # C_c for 8 modules + the inner heatsink (~5 kg Al equivalent with its fins and fan).
        c_air_j_per_k: 11500.0
        c_cell_j_per_k: 4700.0
      sink:                      # outer heatsink (0: outer face at ambient)
        r_k_per_w: 0.0
        c_j_per_k: 0.0
      load:                      # product in the chamber, its own node (0 kg: empty chamber)
        mass_kg: 0.0
        c_j_per_kg_k: 3980.0     # cherry tomatoes (the paper's validation load, ~4 kg)
        ha_w_per_k: 8.0          # surface conductance to the air (~0.8 m2 of fruit, h ~ 10)
      sensors:                   # delays calibrated on Table 5's dead times (0.83 / 1.00 / 1.17 min)
        face_lag_s: 15.0         # NTC bead in epoxy on the module face
        face_delay_s: 35.0       # conduction through the heatsink base to the NTC position
        air_lag_s: 10.0          # SHTC3 in its vented housing
        air_delay_s: 80.0        # transport from the diffuser to the sensor (fan loop)
      humidity:
        volume_m3: 0.144         # 600 x 600 x 400 mm inner volume
        initial_rh: 0.5
        ambient_rh: 0.5
        condensation_m3_per_s: 0.002   # air volume flow whose excess vapour condenses on the
                                       # cold heatsink (fan-driven mass transfer)
      door:
        exchange_m3_per_s: 0.01  # air exchanged with the room while the door is open
