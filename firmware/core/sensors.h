/* Non-blocking state machines of the chamber's digital air sensors, by their datasheets, over
 * an I/O interface the ESP32 glue implements with ESP-IDF (and the host tests with fakes).
 * Call pc_*_poll once per control tick; it does at most one bus transaction and never waits.
 *
 * SHTC3 (Sensirion datasheet v4): wake-up 0x3517, then >= 240 us; measure 0x7866 (normal
 * mode, T first, no clock stretching), then >= 12.1 ms; read 6 bytes (CRC-8 per word); sleep
 * 0xB098. DS18B20 (Maxim datasheet 19-7487): CONVERT T (0x44) to every probe, then >= 750 ms at
 * 12 bit; READ SCRATCHPAD (0xBE) of each probe, CRC-8 over 9 bytes; the bus is searched again
 * every rescan_ms for probes that were replaced or came back. A sensor that fails max_misses
 * reads in a row (no answer, CRC error, the 85 degC power-on value) reads PC_NO_READING, which
 * the core treats as a sensor fault. */
#ifndef PC_SENSORS_H
#define PC_SENSORS_H

#include <stddef.h>
#include <stdint.h>

#define PC_SHTC3_WAKE_MS 1u          /* >= 240 us on a 1 ms clock */
#define PC_SHTC3_CONVERSION_MS 14u   /* >= 12.1 ms: 13 whole ms of a floor()-ed ms clock, + 1 */
#define PC_DS18B20_CONVERSION_MS 752u  /* >= 750 ms at 12 bit, + the ms clock's floor */
#define PC_MAX_PROBES 4

typedef struct {
    int (*write)(void *ctx, const uint8_t *data, size_t n);   /* 0 on success */
    int (*read)(void *ctx, uint8_t *data, size_t n);          /* 0 on success */
    void *ctx;
} pc_i2c_io;

typedef struct {
    int state;
    uint32_t since_ms, period_ms;
    unsigned misses, max_misses;
    int16_t t_centi;               /* the last good reading, PC_NO_READING once failed */
    uint16_t rh_centi;             /* 0xFFFF once failed */
    uint32_t reads, failures;
} pc_shtc3;

void pc_shtc3_init(pc_shtc3 *s, uint32_t now_ms, uint32_t period_ms, unsigned max_misses);
void pc_shtc3_poll(pc_shtc3 *s, uint32_t now_ms, const pc_i2c_io *io);

typedef struct {
    /* up to max addresses of the probes on the bus into addr; returns how many, < 0 on error */
    int (*search)(void *ctx, uint64_t *addr, int max);
    int (*convert_all)(void *ctx);                                 /* 0 on success */
    int (*read_scratchpad)(void *ctx, uint64_t addr, uint8_t pad[9]);   /* 0 on success */
    void *ctx;
} pc_onewire_io;

typedef struct {
    int state, next;               /* next: the probe read next */
    int n_expected;                /* the probes the board carries: slots 0..n_expected-1 */
    uint64_t addr[PC_MAX_PROBES];  /* 0: slot empty */
    int16_t t_centi[PC_MAX_PROBES];
    unsigned misses[PC_MAX_PROBES], max_misses;
    uint32_t since_ms, last_scan_ms, rescan_ms;
    int scanned;
    uint32_t scans, reads, failures;
} pc_ds18b20;

void pc_ds18b20_init(pc_ds18b20 *d, uint32_t now_ms, int n_expected, uint32_t rescan_ms,
                     unsigned max_misses);
void pc_ds18b20_poll(pc_ds18b20 *d, uint32_t now_ms, const pc_onewire_io *io);

#endif
