/* The SHTC3 and DS18B20 state machines (core/sensors.c) against fake buses, in simulated
 * milliseconds: the datasheet waits are kept, nothing blocks, CRC errors and silent probes
 * become faults after max_misses reads, probes are found again by the periodic re-scan. */
#include "../core/chamber_core.h"
#include "../core/sensor_codecs.h"
#include "../core/sensors.h"

#include <stdio.h>
#include <string.h>

static int failures;
#define CHECK(cond, ...) do { if (!(cond)) { failures++; fprintf(stderr, "FAIL %s:%d: ", \
    __FILE__, __LINE__); fprintf(stderr, __VA_ARGS__); fputc('\n', stderr); } } while (0)

/* --- a fake SHTC3 --------------------------------------------------------------------------- */
typedef struct {
    uint32_t now, wake_at, measure_at;
    int awake, measuring, fail_io, bad_crc, early_reads, reads, wake_too_soon;
    uint16_t raw_t, raw_rh;
} fake_sht;

static int sht_write(void *ctx, const uint8_t *d, size_t n)
{
    fake_sht *f = ctx;
    if (f->fail_io || n != 2)
        return -1;
    if (d[0] == 0x35 && d[1] == 0x17) {
        f->awake = 1;
        f->wake_at = f->now;
    } else if (d[0] == 0x78 && d[1] == 0x66) {
        if (!f->awake || f->now - f->wake_at < 1u)
            f->wake_too_soon++;
        f->measuring = 1;
        f->measure_at = f->now;
    } else if (d[0] == 0xB0 && d[1] == 0x98) {
        f->awake = 0;
    }
    return 0;
}

static int sht_read(void *ctx, uint8_t *d, size_t n)
{
    fake_sht *f = ctx;
    if (f->fail_io || n != 6)
        return -1;
    /* on a floor()-ed ms clock, an elapsed count of m ms is at least m - 1 real ms: 12.1 ms
     * needs m >= 14 */
    if (!f->measuring || f->now - f->measure_at < 14u)
        f->early_reads++;
    f->reads++;
    f->measuring = 0;
    d[0] = (uint8_t)(f->raw_t >> 8);
    d[1] = (uint8_t)f->raw_t;
    d[2] = pc_shtc3_crc8(d, 2) ^ (uint8_t)(f->bad_crc ? 1 : 0);
    d[3] = (uint8_t)(f->raw_rh >> 8);
    d[4] = (uint8_t)f->raw_rh;
    d[5] = pc_shtc3_crc8(d + 3, 2);
    return 0;
}

static void test_shtc3(void)
{
    fake_sht f = {0};
    pc_i2c_io io = {sht_write, sht_read, &f};
    pc_shtc3 s;
    f.raw_t = 0x6666;     /* 25.00 degC */
    f.raw_rh = 0x8000;    /* 50.00 %RH */
    pc_shtc3_init(&s, 0, 1000, 3);
    CHECK(s.t_centi == PC_NO_READING, "no reading before the first conversion");
    for (f.now = 0; f.now < 10000; f.now++)
        pc_shtc3_poll(&s, f.now, &io);
    CHECK(f.reads == 10, "one read a second (got %d)", f.reads);
    CHECK(f.early_reads == 0 && f.wake_too_soon == 0,
          "read >= 12.1 ms after the measure command, measure >= 240 us after wake-up");
    CHECK(s.t_centi == 2500 && s.rh_centi == 5000, "25.00 degC, 50.00 %%RH (%d, %u)",
          s.t_centi, s.rh_centi);
    /* CRC errors: the last good value holds for 2 misses, the 3rd makes it a fault */
    f.bad_crc = 1;
    for (; f.now < 11500; f.now++)
        pc_shtc3_poll(&s, f.now, &io);
    CHECK(s.misses == 2 && s.t_centi == 2500, "two CRC errors: still the last good reading");
    for (; f.now < 13500; f.now++)
        pc_shtc3_poll(&s, f.now, &io);
    CHECK(s.t_centi == PC_NO_READING && s.rh_centi == 0xFFFF, "third miss: no reading");
    f.bad_crc = 0;
    f.fail_io = 1;                        /* the sensor stops answering (NACK on the bus) */
    for (; f.now < 20000; f.now++)
        pc_shtc3_poll(&s, f.now, &io);
    CHECK(s.t_centi == PC_NO_READING, "a silent sensor stays a fault");
    f.fail_io = 0;
    for (; f.now < 21100; f.now++)
        pc_shtc3_poll(&s, f.now, &io);
    CHECK(s.t_centi == 2500 && s.misses == 0, "back on the first good read");
}

/* --- a fake 1-Wire bus with DS18B20 probes -------------------------------------------------- */
#define NPROBE 3
typedef struct {
    uint32_t now, convert_at;
    int converted, early_reads, reads, searches, crc_error_of, zero_pad_of, power_on_of;
    uint64_t addr[NPROBE];
    int present[NPROBE];
    int16_t raw[NPROBE];
} fake_bus;

static int ow_search(void *ctx, uint64_t *addr, int max)
{
    fake_bus *b = ctx;
    int n = 0;
    b->searches++;
    for (int i = 0; i < NPROBE && n < max; i++)
        if (b->present[i])
            addr[n++] = b->addr[i];
    return n;
}

static int ow_convert(void *ctx)
{
    fake_bus *b = ctx;
    b->converted = 1;
    b->convert_at = b->now;
    return 0;
}

static int ow_read(void *ctx, uint64_t addr, uint8_t pad[9])
{
    fake_bus *b = ctx;
    for (int i = 0; i < NPROBE; i++) {
        if (b->addr[i] != addr || !b->present[i])
            continue;
        b->reads++;
        if (!b->converted || b->now - b->convert_at < 751u)   /* m - 1 >= 750 ms */
            b->early_reads++;
        {
            uint8_t p[9] = {(uint8_t)b->raw[i], (uint8_t)((uint16_t)b->raw[i] >> 8), 0x4B, 0x46,
                            0x7F, 0xFF, 0x0F, 0x10, 0};
            if (i == b->power_on_of) {
                p[0] = 0x50;
                p[1] = 0x05;
            }
            p[8] = pc_onewire_crc8(p, 8);
            if (i == b->crc_error_of)
                p[8] ^= 0x55;
            if (i == b->zero_pad_of)
                memset(p, 0, 9);
            memcpy(pad, p, 9);
        }
        return 0;
    }
    return -1;                            /* no presence pulse */
}

static void run(pc_ds18b20 *d, fake_bus *b, const pc_onewire_io *io, uint32_t until)
{
    for (; b->now < until; b->now++)
        pc_ds18b20_poll(d, b->now, io);
}

static void test_ds18b20(void)
{
    fake_bus b = {0};
    pc_onewire_io io = {ow_search, ow_convert, ow_read, &b};
    pc_ds18b20 d;
    b.addr[0] = 0x28AA000000000001ull;
    b.addr[1] = 0x28AA000000000002ull;
    b.addr[2] = 0x28AA000000000003ull;     /* the spare, plugged in later */
    b.present[0] = b.present[1] = 1;
    b.raw[0] = 0x0191;                      /* +25.0625 degC */
    b.raw[1] = (int16_t)0xFF5E;             /* -10.125 degC */
    b.raw[2] = 0x0050;                      /* +5.0 degC */
    b.crc_error_of = b.zero_pad_of = b.power_on_of = -1;
    pc_ds18b20_init(&d, 0, 2, 60000, 3);
    run(&d, &b, &io, 10000);
    CHECK(b.early_reads == 0, "every scratchpad read >= 750 ms after CONVERT T");
    CHECK(d.t_centi[0] == 2506 && d.t_centi[1] == -1013, "two probes read (%d, %d)",
          d.t_centi[0], d.t_centi[1]);
    CHECK(b.reads >= 2 * 12 && b.reads <= 2 * 14, "a conversion every ~753 ms (%d reads)",
          b.reads);
    /* a CRC error, the 85 degC power-on value and an all-zero scratchpad are misses */
    b.crc_error_of = 0;
    b.power_on_of = 1;
    run(&d, &b, &io, 10000 + 2 * 760);
    CHECK(d.t_centi[0] == 2506 && d.t_centi[1] == -1013 && d.misses[0] == 2 && d.misses[1] == 2,
          "two misses: the last good readings hold");
    run(&d, &b, &io, 10000 + 4 * 760);
    CHECK(d.t_centi[0] == PC_NO_READING && d.t_centi[1] == PC_NO_READING,
          "three misses: no reading (a fault)");
    b.crc_error_of = b.power_on_of = -1;
    b.zero_pad_of = 1;
    run(&d, &b, &io, 10000 + 6 * 760);
    CHECK(d.t_centi[0] == 2506 && d.t_centi[1] == PC_NO_READING,
          "a good CRC over nine zero bytes (a shorted bus) is not a reading");
    b.zero_pad_of = -1;
    /* probe 1 unplugged, the spare plugged in: found by the next re-scan, in the free slot */
    b.present[1] = 0;
    b.present[2] = 1;
    {
        int scans = b.searches;
        run(&d, &b, &io, 75000);
        CHECK(b.searches == scans + 1, "re-scanned once a minute (%d)", b.searches - scans);
    }
    CHECK(d.addr[1] == b.addr[2] && d.t_centi[1] == 500 && d.t_centi[0] == 2506,
          "the replacement probe reads in the failed probe's slot (%d)", d.t_centi[1]);
    /* a board with more probes expected than found: the empty slot is a fault */
    pc_ds18b20_init(&d, b.now, 3, 60000, 3);
    b.present[1] = 0;
    run(&d, &b, &io, b.now + 5000);
    CHECK(d.t_centi[0] == 2506 && d.t_centi[1] == 500 && d.t_centi[2] == PC_NO_READING,
          "3 expected, 2 present: the missing one reads no reading");
}

int main(void)
{
    test_shtc3();
    test_ds18b20();
    if (failures)
        fprintf(stderr, "%d failure(s)\n", failures);
    else
        printf("sensors: all tests passed\n");
    return failures ? 1 : 0;
}
