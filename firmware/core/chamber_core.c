/* See chamber_core.h. */
#include "chamber_core.h"

#include <math.h>
#include <string.h>

#define FW_MAJOR 0u
#define FW_MINOR 3u

static uint16_t rd16(const uint8_t *b) { return (uint16_t)(b[0] | (b[1] << 8)); }
static void wr16(uint8_t *b, uint16_t v) { b[0] = (uint8_t)v; b[1] = (uint8_t)(v >> 8); }
static void wr32(uint8_t *b, uint32_t v)
{
    for (int k = 0; k < 4; k++)
        b[k] = (uint8_t)(v >> (8 * k));
}

pc_config pc_default_config(void)
{
    pc_config c = {500u, -1500, 16500, -1000, 6000, 200u, 100u};
    return c;
}

void pc_core_init(pc_core *c, uint32_t now_ms)
{
    memset(c, 0, sizeof *c);
    c->cfg = pc_default_config();
    c->last_cmd_ms = now_ms;
    c->polarity_since_ms = now_ms - c->cfg.dead_time_ms;   /* idle since before boot */
    pc_decoder_init(&c->dec);
}

static int config_valid(const pc_config *k)
{
    return k->watchdog_ms >= 50u && k->face_min < k->face_max && k->air_min < k->air_max &&
           k->telemetry_period_ms >= 10u;
}

static size_t reply(pc_core *c, uint8_t type, const uint8_t *data, size_t n, uint8_t *tx,
                    size_t cap)
{
    return pc_encode_frame(tx, cap, 0x02u, 0x01u, type, c->tx_seq++, data, n);
}

static size_t ack(pc_core *c, uint16_t seq, uint8_t status, uint8_t *tx, size_t cap)
{
    uint8_t d[3];
    wr16(d, seq);
    d[2] = status;
    return reply(c, PC_ACK, d, 3, tx, cap);
}

static size_t handle(pc_core *c, const pc_frame *f, uint32_t now_ms, uint8_t *tx, size_t cap)
{
    if (c->rx_seq_known && f->seq != c->next_rx_seq)
        c->rx_lost += (uint16_t)(f->seq - c->next_rx_seq);
    c->next_rx_seq = (uint16_t)(f->seq + 1u);
    c->rx_seq_known = 1;
    c->rx_ok++;
    switch (f->type) {
    case PC_HELLO: {
        uint8_t d[6];
        c->hello_ok = rd16(f->data) == PC_PROTOCOL_VERSION;
        wr16(d, PC_PROTOCOL_VERSION);
        d[2] = FW_MAJOR;
        d[3] = FW_MINOR;
        d[4] = PC_MAX_FACE;
        d[5] = PC_MAX_AIR;
        return reply(c, PC_HELLO_ACK, d, 6, tx, cap);
    }
    case PC_COMMAND: {
        int16_t duty = (int16_t)rd16(f->data);
        if (!c->hello_ok)
            return ack(c, f->seq, PC_ACK_VERSION, tx, cap);
        if (duty > 10000 || duty < -10000 || f->data[2] > 1u)
            return ack(c, f->seq, PC_ACK_RANGE, tx, cap);
        c->duty_cmd = duty;
        c->enabled = f->data[2];
        c->last_cmd_ms = now_ms;
        return ack(c, f->seq, PC_ACK_OK, tx, cap);
    }
    case PC_CONFIG: {
        pc_config k;
        k.watchdog_ms = rd16(f->data);
        k.face_min = (int16_t)rd16(f->data + 2);
        k.face_max = (int16_t)rd16(f->data + 4);
        k.air_min = (int16_t)rd16(f->data + 6);
        k.air_max = (int16_t)rd16(f->data + 8);
        k.dead_time_ms = rd16(f->data + 10);
        k.telemetry_period_ms = rd16(f->data + 12);
        if (!config_valid(&k))
            return ack(c, f->seq, PC_ACK_RANGE, tx, cap);
        c->cfg = k;
        return ack(c, f->seq, PC_ACK_OK, tx, cap);
    }
    case PC_HEARTBEAT:
        c->last_cmd_ms = now_ms;      /* the host is alive; the duty stays as commanded */
        return 0;
    default:
        return ack(c, f->seq, PC_ACK_STATE, tx, cap);
    }
}

void pc_core_rx_byte(pc_core *c, uint8_t byte, uint32_t now_ms, uint8_t *tx, size_t cap,
                     size_t *tx_len)
{
    pc_frame f;
    uint32_t rejected = c->dec.rejected;
    *tx_len = 0;
    if (pc_decoder_feed(&c->dec, byte, &f) && f.dst == 0x02u)
        *tx_len = handle(c, &f, now_ms, tx, cap);
    c->rx_rejected += c->dec.rejected - rejected;
}

int16_t pc_core_step(pc_core *c, uint32_t now_ms, const pc_sensors *s)
{
    uint16_t faults = 0;
    int16_t duty = c->duty_cmd;
    int want;
    /* signed age: a command stamped a little after this tick's time (received by another task)
     * is fresh, not 49 days old */
    if ((int32_t)(now_ms - c->last_cmd_ms) > (int32_t)c->cfg.watchdog_ms)
        faults |= PC_FAULT_WATCHDOG;
    if (!c->enabled)
        faults |= PC_FAULT_DISABLED;
    if (s->n_face == 0)
        faults |= PC_FAULT_SENSOR;
    for (int i = 0; i < s->n_face && i < PC_MAX_FACE; i++) {
        if (s->face[i] == PC_NO_READING)
            faults |= PC_FAULT_SENSOR;
        else if (s->face[i] > c->cfg.face_max)
            faults |= PC_FAULT_FACE_HOT;
        else if (s->face[i] < c->cfg.face_min)
            faults |= PC_FAULT_FACE_COLD;
    }
    for (int i = 0; i < s->n_air && i < PC_MAX_AIR; i++)
        if (s->air[i] != PC_NO_READING && (s->air[i] > c->cfg.air_max ||
                                           s->air[i] < c->cfg.air_min))
            faults |= PC_FAULT_AIR_RANGE;
    /* any doubt, or a temperature past its limit: zero duty (the modules never run at power
     * unattended or out of range); the flags say why */
    if (faults & (PC_FAULT_WATCHDOG | PC_FAULT_DISABLED | PC_FAULT_SENSOR | PC_FAULT_AIR_RANGE |
                  PC_FAULT_FACE_HOT | PC_FAULT_FACE_COLD))
        duty = 0;
    /* polarity dead time: a reversal passes through zero for dead_time_ms; going back to the
     * polarity last driven needs none */
    want = duty > 0 ? 1 : (duty < 0 ? -1 : 0);
    if (want != 0) {
        if (c->last_polarity != 0 && want != c->last_polarity) {
            if (c->polarity != 0) {              /* still driving the old polarity: stop */
                c->polarity = 0;
                c->polarity_since_ms = now_ms;
            }
            if (now_ms - c->polarity_since_ms < c->cfg.dead_time_ms) {
                faults |= PC_FAULT_DEAD_TIME;
                duty = 0;
            } else {
                c->polarity = c->last_polarity = want;
            }
        } else {
            c->polarity = c->last_polarity = want;
        }
    } else if (c->polarity != 0) {
        c->polarity = 0;
        c->polarity_since_ms = now_ms;
    }
    c->faults = faults;
    c->duty_applied = duty;
    return duty;
}

size_t pc_core_telemetry(pc_core *c, uint32_t now_ms, const pc_sensors *s, uint8_t *out,
                         size_t cap)
{
    uint8_t d[22 + 1 + 2 * PC_MAX_FACE + 1 + 2 * PC_MAX_AIR];
    size_t n = 22;
    uint32_t period = c->cfg.telemetry_period_ms;
    if (c->tx_started && (int32_t)(now_ms - c->last_tx_ms) < (int32_t)period)
        return 0;
    /* stay on the period's grid, so the caller's tick jitter does not accumulate into a slower
     * rate; (re)start the grid after a stall of two periods or more */
    if (c->tx_started && now_ms - c->last_tx_ms < 2u * period)
        c->last_tx_ms += period;
    else
        c->last_tx_ms = now_ms;
    c->tx_started = 1;
    wr32(d, now_ms);
    wr16(d + 4, (uint16_t)c->duty_applied);
    wr16(d + 6, c->faults);
    wr16(d + 8, s->humidity);
    wr32(d + 10, c->rx_ok);
    wr32(d + 14, c->rx_rejected);
    wr32(d + 18, c->rx_lost);
    d[n++] = s->n_face;
    for (int i = 0; i < s->n_face && i < PC_MAX_FACE; i++, n += 2)
        wr16(d + n, (uint16_t)s->face[i]);
    d[n++] = s->n_air;
    for (int i = 0; i < s->n_air && i < PC_MAX_AIR; i++, n += 2)
        wr16(d + n, (uint16_t)s->air[i]);
    return reply(c, PC_TELEMETRY, d, n, out, cap);
}

int16_t pc_ntc_centi(uint32_t adc_sum, uint16_t n, uint16_t fs, float v_ref, float v_min,
                     float v_max, float r_fixed, float r25, float beta)
{
    float v, r, t;
    if (n == 0 || fs == 0)
        return PC_NO_READING;
    v = (float)adc_sum / (float)n / (float)fs * v_ref;
    if (v < v_min || v > v_max)
        return PC_NO_READING;
    r = r_fixed * (v_ref / v - 1.0f);
    t = 1.0f / (1.0f / 298.15f + logf(r / r25) / beta) - 273.15f;
    return (int16_t)lrintf(t * 100.0f);
}
