/* The firmware's portable core: command handling, watchdog, interlocks, polarity dead time,
 * NTC conversion and telemetry scheduling. No hardware, no malloc; the ESP32 glue calls
 * pc_core_rx_byte for every received byte, pc_core_step once per control tick with fresh sensor
 * values, applies the returned duty to the H-bridge, and sends what pc_core_telemetry returns. */
#ifndef PC_CHAMBER_CORE_H
#define PC_CHAMBER_CORE_H

#include "protocol.h"

#define PC_MAX_FACE 4
#define PC_MAX_AIR 4
#define PC_NO_READING ((int16_t)-32768)

enum pc_fault {
    PC_FAULT_WATCHDOG = 1u << 0, PC_FAULT_FACE_HOT = 1u << 1, PC_FAULT_FACE_COLD = 1u << 2,
    PC_FAULT_AIR_RANGE = 1u << 3, PC_FAULT_SENSOR = 1u << 4, PC_FAULT_DEAD_TIME = 1u << 5,
    PC_FAULT_DISABLED = 1u << 6, PC_FAULT_CONFIG = 1u << 7
};
enum pc_ack_status { PC_ACK_OK = 0, PC_ACK_RANGE = 1, PC_ACK_STATE = 2, PC_ACK_VERSION = 3 };

typedef struct {
    uint16_t watchdog_ms;
    int16_t face_min, face_max, air_min, air_max;   /* 0.01 degC */
    uint16_t dead_time_ms;
    uint16_t telemetry_period_ms;
} pc_config;

typedef struct {
    uint8_t n_face, n_air;
    int16_t face[PC_MAX_FACE];     /* 0.01 degC, PC_NO_READING when missing */
    int16_t air[PC_MAX_AIR];
    uint16_t humidity;             /* 0.01 %RH, 0xFFFF none */
} pc_sensors;

typedef struct {
    pc_config cfg;
    int hello_ok, enabled;
    int16_t duty_cmd, duty_applied;       /* 0.01 % of full scale, + heats */
    uint32_t last_cmd_ms, polarity_since_ms;
    int polarity;                          /* driving now: +1 heating, -1 cooling, 0 none */
    int last_polarity;                     /* the last polarity driven */
    uint16_t faults;
    uint32_t rx_ok, rx_rejected, rx_lost;
    uint16_t next_rx_seq;
    int rx_seq_known;
    uint16_t tx_seq;
    uint32_t last_tx_ms;
    int tx_started;
    pc_decoder dec;
} pc_core;

void pc_core_init(pc_core *c, uint32_t now_ms);
pc_config pc_default_config(void);
/* Handle one received byte; a reply (ACK / HELLO_ACK) is encoded into tx, *tx_len its size. */
void pc_core_rx_byte(pc_core *c, uint8_t byte, uint32_t now_ms, uint8_t *tx, size_t cap,
                     size_t *tx_len);
/* One control tick: the duty to drive now (0 on any doubt), faults updated. */
int16_t pc_core_step(pc_core *c, uint32_t now_ms, const pc_sensors *s);
/* A TELEMETRY frame when one is due (every telemetry_period_ms), else 0. */
size_t pc_core_telemetry(pc_core *c, uint32_t now_ms, const pc_sensors *s, uint8_t *out,
                         size_t cap);

/* NTC at the top of a divider to v_ref, fixed resistor to ground, read as the sum of n ADC
 * conversions of full scale fs: temperature in 0.01 degC by the beta equation, PC_NO_READING
 * outside the ADC's usable window [v_min, v_max] (volts). */
int16_t pc_ntc_centi(uint32_t adc_sum, uint16_t n, uint16_t fs, float v_ref, float v_min,
                     float v_max, float r_fixed, float r25, float beta);

#endif
