/* The chamber board's sensor front end, shared by the ESP32 glue and the virtual ESP32 (the
 * wiring is firmware/README.md). Values only: no hardware access. */
#ifndef PC_BOARD_H
#define PC_BOARD_H

#include "chamber_core.h"

/* Face NTCs: 10 kOhm at 25 degC, beta 3950 K, at the top of a divider from 3.3 V, 5.1 kOhm
 * (0.1 %) to ground, read by ADC1 at 12 dB attenuation. The ADC is linear only inside
 * 0.15...2.45 V (ESP32 datasheet, ADC characteristics), so the NTC reads about -20...+70 degC:
 * readings outside are "no reading", and the face limits must lie inside. */
#define PC_NTC_VREF_V 3.3f
#define PC_NTC_VMIN_V 0.15f
#define PC_NTC_VMAX_V 2.45f
#define PC_NTC_RFIXED_OHM 5100.0f
#define PC_NTC_R25_OHM 10000.0f
#define PC_NTC_BETA_K 3950.0f
#define PC_ADC_FULL_SCALE 4095u
#define PC_ADC_SAMPLES 16u

/* Air sensors: SHTC3 -40...125 degC, DS18B20 -55...125 degC: together -40...125 degC. */
#define PC_AIR_LO_CENTI ((int16_t)-4000)
#define PC_AIR_HI_CENTI ((int16_t)12500)

/* how many of each the board carries (missing ones are sensor faults) */
#define PC_BOARD_N_FACE 2
#define PC_BOARD_N_DS18B20 2            /* plus the SHTC3: n_air = 1 + PC_BOARD_N_DS18B20 */

/* a sensor that fails this many reads in a row reads "no reading" (a fault) */
#define PC_SENSOR_MAX_MISSES 3u

static inline pc_readable pc_board_readable(void)
{
    pc_readable r;
    pc_ntc_window(PC_NTC_VREF_V, PC_NTC_VMIN_V, PC_NTC_VMAX_V, PC_NTC_RFIXED_OHM, PC_NTC_R25_OHM,
                  PC_NTC_BETA_K, &r.face_lo, &r.face_hi);
    r.air_lo = PC_AIR_LO_CENTI;
    r.air_hi = PC_AIR_HI_CENTI;
    return r;
}

#endif
