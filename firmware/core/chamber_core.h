/* The firmware's portable core: handshake, commands, watchdog, interlocks, polarity dead time,
 * NTC conversion and telemetry scheduling. No hardware, no malloc; the ESP32 glue calls
 * pc_core_rx_byte for every received byte, pc_core_step once per control tick with fresh sensor
 * values, applies the returned duty to the H-bridge, and sends what pc_core_telemetry returns.
 *
 * Safety rules (each host-tested in test/test_core.c):
 *  - the duty is zero unless a valid HELLO handshake holds (a HELLO of another version, or a
 *    new HELLO, ends the session: zero duty, disabled, default configuration);
 *  - only COMMAND frames feed the watchdog; once expired it stays latched until the next
 *    COMMAND, so the age can never wrap back to "fresh" (2^31 ms is 24.9 days);
 *  - CONFIG is accepted only after HELLO and only inside PC_CFG_* and the readable range of the
 *    configured sensors, else a NACK names the refused field;
 *  - a missing or failed face or air sensor, or a temperature past its limit, zeroes the duty;
 *  - a polarity reversal passes through zero for dead_time_ms (>= 100 ms). */
#ifndef PC_CHAMBER_CORE_H
#define PC_CHAMBER_CORE_H

#include "protocol.h"

#define PC_MAX_FACE 4
#define PC_MAX_AIR 4
#define PC_NO_READING ((int16_t)-32768)

/* the safe CONFIG ranges */
#define PC_CFG_WATCHDOG_MIN_MS 100u
#define PC_CFG_WATCHDOG_MAX_MS 2000u
#define PC_CFG_DEAD_TIME_MIN_MS 100u
#define PC_CFG_DEAD_TIME_MAX_MS 10000u
#define PC_CFG_TELEMETRY_MIN_MS 10u
#define PC_CFG_TELEMETRY_MAX_MS 1000u

enum pc_fault {
    PC_FAULT_WATCHDOG = 1u << 0, PC_FAULT_FACE_HOT = 1u << 1, PC_FAULT_FACE_COLD = 1u << 2,
    PC_FAULT_AIR_RANGE = 1u << 3, PC_FAULT_SENSOR = 1u << 4, PC_FAULT_DEAD_TIME = 1u << 5,
    PC_FAULT_DISABLED = 1u << 6, PC_FAULT_CONFIG = 1u << 7, PC_FAULT_NO_HANDSHAKE = 1u << 8
};
/* ACK status: 0 accepted; every other value is a refusal (NACK) and says why */
enum pc_ack_status {
    PC_ACK_OK = 0, PC_ACK_RANGE = 1, PC_ACK_STATE = 2, PC_ACK_VERSION = 3,
    PC_ACK_WATCHDOG = 4, PC_ACK_DEAD_TIME = 5, PC_ACK_FACE_LIMITS = 6, PC_ACK_AIR_LIMITS = 7,
    PC_ACK_TELEMETRY = 8
};

typedef struct {
    uint16_t watchdog_ms;
    int16_t face_min, face_max, air_min, air_max;   /* 0.01 degC */
    uint16_t dead_time_ms;
    uint16_t telemetry_period_ms;
} pc_config;

/* What the board's sensors can read (0.01 degC): limits outside it could never trigger. */
typedef struct {
    int16_t face_lo, face_hi, air_lo, air_hi;
} pc_readable;

typedef struct {
    uint8_t n_face, n_air;         /* the configured sensors (missing ones read PC_NO_READING) */
    int16_t face[PC_MAX_FACE];     /* 0.01 degC, PC_NO_READING when missing or failed */
    int16_t air[PC_MAX_AIR];
    uint16_t humidity;             /* 0.01 %RH, 0xFFFF none */
} pc_sensors;

typedef struct {
    pc_config cfg;
    pc_readable readable;
    int hello_ok, enabled;
    int watchdog_tripped;                 /* latched until the next COMMAND */
    int16_t duty_cmd, duty_applied;       /* 0.01 % of full scale, + heats */
    uint32_t last_cmd_ms, polarity_since_ms;
    int polarity;                          /* driving now: +1 heating, -1 cooling, 0 none */
    int last_polarity;                     /* the last polarity driven */
    uint16_t faults;
    uint16_t board_faults;                 /* set by the glue (PC_FAULT_CONFIG), kept */
    uint32_t rx_ok, rx_rejected, rx_lost, rx_commands;
    uint16_t next_rx_seq;
    int rx_seq_known;
    uint16_t tx_seq;
    uint32_t last_tx_ms;
    int tx_started;
    pc_decoder dec;
} pc_core;

void pc_core_init(pc_core *c, uint32_t now_ms, const pc_readable *readable);
/* The default configuration clipped into what the sensors can read. */
pc_config pc_default_config(const pc_readable *readable);
/* PC_ACK_OK when k is inside the safe ranges and the readable window, else the NACK status. */
uint8_t pc_config_check(const pc_config *k, const pc_readable *readable);
/* Handle one received byte; a reply (ACK / HELLO_ACK) is encoded into tx, *tx_len its size. */
void pc_core_rx_byte(pc_core *c, uint8_t byte, uint32_t now_ms, uint8_t *tx, size_t cap,
                     size_t *tx_len);
/* The board's own initialisation failed (a driver, the ADC calibration): PC_FAULT_CONFIG from
 * now on, zero duty. */
void pc_core_board_fault(pc_core *c);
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
/* The temperatures (0.01 degC) at the two ends of that window: what the NTC can read. */
void pc_ntc_window(float v_ref, float v_min, float v_max, float r_fixed, float r25, float beta,
                   int16_t *lo, int16_t *hi);

#endif
