/* See protocol.h and firmware/PROTOCOL.md. */
#include "protocol.h"

#include <string.h>

uint32_t pc_crc32(const uint8_t *data, size_t len)
{
    uint32_t crc = 0xFFFFFFFFu;
    for (size_t i = 0; i < len; i++) {
        crc ^= data[i];
        for (int k = 0; k < 8; k++)
            crc = (crc >> 1) ^ (0xEDB88320u & (0u - (crc & 1u)));
    }
    return crc ^ 0xFFFFFFFFu;
}

static int put(uint8_t *out, size_t cap, size_t *n, uint8_t b)
{
    if (b == PC_FLAG || b == PC_ESC) {
        if (*n + 2 > cap)
            return 0;
        out[(*n)++] = PC_ESC;
        out[(*n)++] = (uint8_t)(b ^ 0x20u);
    } else {
        if (*n + 1 > cap)
            return 0;
        out[(*n)++] = b;
    }
    return 1;
}

size_t pc_encode_frame(uint8_t *out, size_t cap, uint8_t src, uint8_t dst, uint8_t type,
                       uint16_t seq, const uint8_t *data, size_t data_len)
{
    uint8_t head[7];
    uint16_t len = (uint16_t)(3u + data_len);
    size_t n = 0;
    uint32_t crc = 0xFFFFFFFFu;
    if (3u + data_len > PC_MAX_LEN || cap < 1)
        return 0;
    head[0] = src;
    head[1] = dst;
    head[2] = (uint8_t)(len & 0xFFu);
    head[3] = (uint8_t)(len >> 8);
    head[4] = type;
    head[5] = (uint8_t)(seq & 0xFFu);
    head[6] = (uint8_t)(seq >> 8);
    out[n++] = PC_FLAG;
    for (size_t i = 0; i < 7; i++)
        if (!put(out, cap, &n, head[i]))
            return 0;
    for (size_t i = 0; i < data_len; i++)
        if (!put(out, cap, &n, data[i]))
            return 0;
    /* CRC over head + data: computed in one pass over a contiguous copy-free sequence */
    {
        uint8_t tmp[PC_MAX_BODY];
        memcpy(tmp, head, 7);
        if (data_len)
            memcpy(tmp + 7, data, data_len);
        crc = pc_crc32(tmp, 7 + data_len);
    }
    for (int k = 0; k < 4; k++)
        if (!put(out, cap, &n, (uint8_t)(crc >> (8 * k))))
            return 0;
    return n;
}

int pc_valid_length(uint8_t type, const uint8_t *data, size_t len)
{
    size_t at_air;
    switch (type) {
    case PC_HELLO: return len == 2;
    case PC_HELLO_ACK: return len == 6;
    case PC_COMMAND: return len == 3;
    case PC_CONFIG: return len == 14;
    case PC_HEARTBEAT: return len == 4;
    case PC_ACK: return len == 3;
    case PC_TELEMETRY:
        if (len < 24)
            return 0;
        at_air = 23u + 2u * data[22];
        return len > at_air && len == at_air + 1u + 2u * data[at_air];
    default: return 0;
    }
}

void pc_decoder_init(pc_decoder *d)
{
    memset(d, 0, sizeof *d);
}

static void start_frame(pc_decoder *d)
{
    if (d->state == 1 && d->n > 0)
        d->rejected++;            /* a frame cut short by the next flag */
    if (d->state == 2 && d->trailing)
        d->rejected++;
    d->state = 1;
    d->n = 0;
    d->escape = 0;
    d->trailing = 0;
}

static int judge(pc_decoder *d, pc_frame *f)
{
    const uint8_t *b = d->body;
    uint16_t len = (uint16_t)(b[2] | (b[3] << 8));
    uint32_t crc = (uint32_t)b[4 + len] | ((uint32_t)b[5 + len] << 8) |
                   ((uint32_t)b[6 + len] << 16) | ((uint32_t)b[7 + len] << 24);
    d->state = 2;
    if (crc != pc_crc32(b, 4u + len) || !pc_valid_length(b[4], b + 7, len - 3u)) {
        d->rejected++;
        return 0;
    }
    f->src = b[0];
    f->dst = b[1];
    f->type = b[4];
    f->seq = (uint16_t)(b[5] | (b[6] << 8));
    f->data_len = (uint16_t)(len - 3u);
    memcpy(f->data, b + 7, f->data_len);
    d->accepted++;
    return 1;
}

int pc_decoder_feed(pc_decoder *d, uint8_t byte, pc_frame *frame)
{
    if (byte == PC_FLAG) {
        start_frame(d);
        return 0;
    }
    if (d->state == 0)
        return 0;
    if (d->state == 2) {
        d->trailing = 1;
        return 0;
    }
    if (d->escape) {
        d->escape = 0;
        if (byte != 0x5Eu && byte != 0x5Du) {   /* invalid escape: drop the frame */
            d->rejected++;
            d->state = 2;
            d->trailing = 0;
            return 0;
        }
        byte ^= 0x20u;
    } else if (byte == PC_ESC) {
        d->escape = 1;
        return 0;
    }
    d->body[d->n++] = byte;
    if (d->n == 4) {
        uint16_t len = (uint16_t)(d->body[2] | (d->body[3] << 8));
        if (len < 3 || len > PC_MAX_LEN) {
            d->rejected++;
            d->state = 2;
            d->trailing = 0;
            return 0;
        }
    }
    if (d->n >= 4 && d->n == 8u + (size_t)(d->body[2] | (d->body[3] << 8)))
        return judge(d, frame);
    return 0;
}
