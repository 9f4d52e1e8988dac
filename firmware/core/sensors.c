/* See sensors.h. */
#include "sensors.h"

#include <string.h>

#include "chamber_core.h"
#include "sensor_codecs.h"

enum { SHT_IDLE, SHT_WOKEN, SHT_MEASURING };

void pc_shtc3_init(pc_shtc3 *s, uint32_t now_ms, uint32_t period_ms, unsigned max_misses)
{
    memset(s, 0, sizeof *s);
    s->state = SHT_IDLE;
    s->period_ms = period_ms;
    s->since_ms = now_ms - period_ms;       /* the first read starts at once */
    s->max_misses = max_misses;
    s->misses = max_misses;                 /* no reading until the first good one */
    s->t_centi = PC_NO_READING;
    s->rh_centi = 0xFFFFu;
}

static void shtc3_miss(pc_shtc3 *s, uint32_t now_ms)
{
    s->failures++;
    if (s->misses < s->max_misses)
        s->misses++;
    if (s->misses >= s->max_misses) {
        s->t_centi = PC_NO_READING;
        s->rh_centi = 0xFFFFu;
    }
    s->state = SHT_IDLE;
    s->since_ms = now_ms;
}

void pc_shtc3_poll(pc_shtc3 *s, uint32_t now_ms, const pc_i2c_io *io)
{
    static const uint8_t wake[2] = {0x35, 0x17}, measure[2] = {0x78, 0x66},
                         sleep_cmd[2] = {0xB0, 0x98};
    uint32_t waited = now_ms - s->since_ms;
    switch (s->state) {
    case SHT_IDLE:
        if (waited < s->period_ms)
            return;
        if (io->write(io->ctx, wake, 2) != 0) {
            shtc3_miss(s, now_ms);
            return;
        }
        s->state = SHT_WOKEN;
        s->since_ms = now_ms;
        return;
    case SHT_WOKEN:
        if (waited < PC_SHTC3_WAKE_MS)
            return;
        if (io->write(io->ctx, measure, 2) != 0) {
            shtc3_miss(s, now_ms);
            return;
        }
        s->state = SHT_MEASURING;
        s->since_ms = now_ms;
        return;
    default: {
        uint8_t raw[6];
        int16_t t;
        uint16_t rh;
        if (waited < PC_SHTC3_CONVERSION_MS)
            return;
        s->reads++;
        if (io->read(io->ctx, raw, 6) != 0 || pc_shtc3_decode(raw, &t, &rh) != 0) {
            shtc3_miss(s, now_ms);
            return;
        }
        (void)io->write(io->ctx, sleep_cmd, 2);    /* a failed sleep costs only power */
        s->t_centi = t;
        s->rh_centi = rh;
        s->misses = 0;
        s->state = SHT_IDLE;
        s->since_ms = now_ms;
        return;
    }
    }
}

enum { DS_SCAN, DS_CONVERT, DS_WAIT, DS_READ };

void pc_ds18b20_init(pc_ds18b20 *d, uint32_t now_ms, int n_expected, uint32_t rescan_ms,
                     unsigned max_misses)
{
    memset(d, 0, sizeof *d);
    d->n_expected = n_expected < PC_MAX_PROBES ? n_expected : PC_MAX_PROBES;
    d->rescan_ms = rescan_ms;
    d->max_misses = max_misses;
    d->state = DS_SCAN;
    d->since_ms = d->last_scan_ms = now_ms;
    for (int i = 0; i < PC_MAX_PROBES; i++) {
        d->t_centi[i] = PC_NO_READING;
        d->misses[i] = max_misses;
    }
}

static void probe_miss(pc_ds18b20 *d, int i)
{
    d->failures++;
    if (d->misses[i] < d->max_misses)
        d->misses[i]++;
    if (d->misses[i] >= d->max_misses)
        d->t_centi[i] = PC_NO_READING;
}


/* a search result: known probes keep their slot, new ones take an empty slot (or the slot of a
 * probe that has failed: a replaced probe) */
static void adopt(pc_ds18b20 *d, const uint64_t *found, int n)
{
    for (int k = 0; k < n; k++) {
        int known = 0, slot = -1;
        for (int i = 0; i < d->n_expected; i++)
            if (d->addr[i] == found[k])
                known = 1;
        if (known || found[k] == 0)
            continue;
        for (int i = 0; i < d->n_expected && slot < 0; i++)
            if (d->addr[i] == 0)
                slot = i;
        for (int i = 0; i < d->n_expected && slot < 0; i++)
            if (d->misses[i] >= d->max_misses) {
                int present = 0;
                for (int j = 0; j < n; j++)
                    present |= found[j] == d->addr[i];
                if (!present)
                    slot = i;
            }
        if (slot >= 0) {
            d->addr[slot] = found[k];
            d->misses[slot] = d->max_misses;   /* no reading until its first good one */
            d->t_centi[slot] = PC_NO_READING;
        }
    }
}

void pc_ds18b20_poll(pc_ds18b20 *d, uint32_t now_ms, const pc_onewire_io *io)
{
    switch (d->state) {
    case DS_SCAN: {
        uint64_t found[PC_MAX_PROBES];
        int n = io->search(io->ctx, found, PC_MAX_PROBES);
        d->scans++;
        d->scanned = 1;
        if (n > 0)
            adopt(d, found, n);
        d->last_scan_ms = now_ms;
        d->state = DS_CONVERT;
        return;
    }
    case DS_CONVERT:
        if (io->convert_all(io->ctx) != 0) {
            for (int i = 0; i < d->n_expected; i++)
                probe_miss(d, i);
            d->state = DS_SCAN;               /* a bus error: look at the bus again */
            return;
        }
        d->since_ms = now_ms;
        d->state = DS_WAIT;
        return;
    case DS_WAIT:
        if (now_ms - d->since_ms < PC_DS18B20_CONVERSION_MS)
            return;
        d->next = 0;
        d->state = DS_READ;
        return;
    default: {
        uint8_t pad[9];
        int i = d->next++;
        if (i < d->n_expected) {               /* one probe per tick */
            if (d->addr[i] == 0) {
                probe_miss(d, i);
            } else {
                d->reads++;
                /* CRC-8 over the 9 bytes, and the configuration register (byte 4) must read
                 * 0RR11111: a shorted bus gives nine zero bytes, whose CRC is zero too */
                if (io->read_scratchpad(io->ctx, d->addr[i], pad) != 0 ||
                    pc_onewire_crc8(pad, 9) != 0 || (pad[4] & 0x9Fu) != 0x1Fu ||
                    pc_ds18b20_centi((uint16_t)(pad[0] | pad[1] << 8)) == PC_NO_READING) {
                    probe_miss(d, i);
                } else {
                    d->t_centi[i] = pc_ds18b20_centi((uint16_t)(pad[0] | pad[1] << 8));
                    d->misses[i] = 0;
                }
            }
            if (d->next < d->n_expected)
                return;
        }
        d->state = now_ms - d->last_scan_ms >= d->rescan_ms ? DS_SCAN : DS_CONVERT;
        return;
    }
    }
}
