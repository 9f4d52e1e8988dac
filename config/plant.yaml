# Nominal nonlinear chamber plant: eqs (1)-(16) of the paper plus the outer heatsink as a node,
# the empty chamber of the paper's identification experiment at 20 degC ambient, calibrated so
# that this experiment (duty -1 -> +1 and +1 -> -1 from 8 h settling, fits of
# core/tuning/identification.py) gives the hardware's Table 5. docs/models.md has the derivation,
# the fit and the tables; units are in the key names.
#
#   identified at 20 degC   Gamma   Omega_h  Omega_c  tau_air  tau_h  tau_c  L_air  L_h   L_c
#   this plant              0.541   136.7    34.27    26.85    11.34  13.04  1.25   0.82  0.82
#   Table 5 (hardware)      0.5441  144.93   34.67    26.85    8.84   18.17  1.17   0.83  1.00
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
        # Face -> air resistance R_theta and wall conductance AU (eq. 12). AU is estimated, not
        # fitted: 50 mm EPS (k 0.031-0.038 W/m K) around the 600 x 600 x 400 mm inside, a box
        # shape factor A/t + 0.54 sum(edges) + 0.15 t per corner = 37.1 m gives 1.30 W/K at
        # k = 0.035, minus the heatsink opening and in series with the two air films (~8 W/m2 K)
        # -> 1.2 W/K (plausible 1.0-1.5). R_theta then follows from Gamma = 1/(1 + R_theta AU)
        # (steady state of eq. 12) and the Omega's (least squares with the heatsink resistance
        # below): 0.706 K/W. That is high for a finned heatsink in a forced flow (0.1-0.3 K/W);
        # it says the inner fan's flow mostly bypasses the fins (natural convection on ~0.5 m2
        # of fins at h 3-5 W/m2 K is 0.4-0.7 K/W). Table 2's temperatures imply 0.18 K/W, but
        # with the outer face at ambient, which no fan-cooled heatsink gives (docs/models.md).
        r_theta_k_per_w: 0.705843       # at a 20 degC film
        r_theta_slope_per_k: 0.0        # film-temperature dependence: not identifiable from
        au_w_per_k: 1.2                 # Table 5 (two step tests), so none
        au_slope_per_k: 0.0
        # Effective heat capacities. C_a from tau_air = C_a R_theta Gamma (the air balance with
        # the face as its input): 4217 J/K = air 174 + diffuser, fan, sensors ~300 + the inner
        # ~20 mm of the EPS walls (~1.5 kg at 1300 J/kg K) + the inner heatsink's fins beyond
        # the face's reach (plausible 2-6 kJ/K). C_c (8 modules and the inner heatsink base,
        # ~5.5 kg Al equivalent with fan and fins, plausible 3-8 kJ/K) is the one value that
        # puts tau_heat and tau_cool at the same relative distance from Table 5 (+28 % / -28 %):
        # the paper's 2:1 ratio is not reproduced; this structure gives 1.15:1 (docs/models.md).
        c_air_j_per_k: 4217.0
        c_cell_j_per_k: 5364.0
      sink:
        # The outer heatsink (400 x 150 mm, 30 mm fins, 11 W fan) as a node; the paper puts the
        # outer face at ambient. It takes what the modules release outside (P_e - q_in, eq. 4)
        # and rejects it through its fan-forced film. r_k_per_w by least squares on Gamma,
        # Omega_h, Omega_c together with R_theta: 0.0555 K/W (data sheets of extruded heatsinks
        # this size at 2-4 m/s: 0.04-0.12 K/W). In full cooling it carries ~570 W and runs at
        # 54 degC (ambient 20), which cuts the cooling from Omega 56 to 34.3; in full heating
        # the modules' cold side releases heat too (dT past the no-load maximum), the sink runs
        # at 37 degC and lifts the face. c_j_per_k: ~3.5 kg of Al (3.2 kJ/K) + clamp plate, fan
        # and the outer ceramics (plausible 3-8 kJ/K; tau_h/tau_c move by < 1 % over it).
        # r_k_per_w: 0 puts the outer face at ambient (the paper's eq. 14).
        r_k_per_w: 0.055495
        c_j_per_k: 6000.0
      load:                      # product in the chamber, its own node (0 kg: empty chamber)
        mass_kg: 0.0
        c_j_per_kg_k: 3980.0     # cherry tomatoes (the paper's validation load, ~4 kg)
        ha_w_per_k: 8.0          # surface conductance to the air (~0.8 m2 of fruit, h ~ 10)
      sensors:                   # delays on Table 5's dead times (0.83 / 1.00 / 1.17 min)
        face_lag_s: 15.0         # NTC bead in epoxy on the module face
        face_delay_s: 35.0       # conduction through the heatsink base to the NTC position
        air_lag_s: 10.0          # SHTC3 in its vented housing
        air_delay_s: 115.0       # transport from the diffuser to the sensor (fan loop)
      humidity:
        volume_m3: 0.144         # 600 x 600 x 400 mm inner volume
        initial_rh: 0.5
        ambient_rh: 0.5
        condensation_m3_per_s: 0.002   # air volume flow whose excess vapour condenses on the
                                       # cold heatsink (fan-driven mass transfer)
      door:
        exchange_m3_per_s: 0.01  # air exchanged with the room while the door is open
