/* Host <-> ESP32 serial protocol, version 1: the C side of firmware/PROTOCOL.md.
 * Portable C99, no hardware, no malloc: every buffer belongs to the caller. */
#ifndef PC_PROTOCOL_H
#define PC_PROTOCOL_H

#include <stddef.h>
#include <stdint.h>

#define PC_PROTOCOL_VERSION 1u
#define PC_FLAG 0x7Eu
#define PC_ESC 0x7Du
#define PC_MAX_LEN 259u                       /* type + seq + data */
#define PC_MAX_BODY (4u + PC_MAX_LEN + 4u)    /* src dst len | type seq data | crc32 */
#define PC_MAX_FRAME (1u + 2u * PC_MAX_BODY)  /* flag + worst-case stuffing */

enum pc_type {
    PC_HELLO = 0x01, PC_HELLO_ACK = 0x02, PC_TELEMETRY = 0x10, PC_COMMAND = 0x20,
    PC_CONFIG = 0x21, PC_HEARTBEAT = 0x30, PC_ACK = 0x31
};

typedef struct {
    uint8_t src, dst, type;
    uint16_t seq;
    uint16_t data_len;
    uint8_t data[PC_MAX_LEN - 3u];
} pc_frame;

typedef struct {
    uint8_t body[PC_MAX_BODY];
    size_t n;            /* unstuffed bytes of the open frame */
    int state;           /* 0 hunting, 1 in frame, 2 judged: skipping to the next flag */
    int escape;          /* the previous byte was PC_ESC */
    int trailing;        /* bytes seen after a judged frame */
    uint32_t accepted, rejected;
} pc_decoder;

uint32_t pc_crc32(const uint8_t *data, size_t len);

/* Encode one frame into out (capacity cap). Returns its length, 0 if it does not fit. */
size_t pc_encode_frame(uint8_t *out, size_t cap, uint8_t src, uint8_t dst, uint8_t type,
                       uint16_t seq, const uint8_t *data, size_t data_len);

void pc_decoder_init(pc_decoder *d);
/* Feed one byte; returns 1 and fills *frame when a valid frame is complete. */
int pc_decoder_feed(pc_decoder *d, uint8_t byte, pc_frame *frame);

/* Payload length check of PROTOCOL.md ("the payload length is the one its type requires"). */
int pc_valid_length(uint8_t type, const uint8_t *data, size_t len);

#endif
