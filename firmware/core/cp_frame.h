/*
 * cp_frame: the serial frame of cartpole-lab's rig protocol (docs/hardware.md), portable C99.
 *
 *   0 0xAA | 1 0x55 | 2 type | 3..4 seq (uint16 LE) | 5 length n (multiple of 4, <= 64)
 *   6.. n/4 IEEE-754 float32 LE | 6+n CRC-16/CCITT-FALSE (LE) of bytes 2 .. 5+n
 *
 * No allocation, no I/O: the parser takes bytes, the encoder writes into a caller's buffer.
 * RAM: one cp_parser is 85 bytes on an 8-bit AVR (88 on x86-64).
 */
#ifndef CP_FRAME_H
#define CP_FRAME_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define CP_PROTOCOL_VERSION 2

#define CP_SYNC1 0xAAu
#define CP_SYNC2 0x55u
#define CP_HEADER_SIZE 6u
#define CP_CRC_SIZE 2u
#define CP_MAX_PAYLOAD 64u
#define CP_MAX_VALUES (CP_MAX_PAYLOAD / 4u)
#define CP_FRAME_MAX (CP_HEADER_SIZE + CP_MAX_PAYLOAD + CP_CRC_SIZE)

/* Frame types (protocol version 1: 0x01..0x04; version 2 adds 0x05..0x08). */
#define CP_COMMAND 0x01u /* host -> rig: [force N] */
#define CP_STATE 0x02u   /* rig -> host: [t, x, x_dot, theta, theta_dot] */
#define CP_RESET 0x03u   /* host -> rig: [] or [x, x_dot, theta, theta_dot] */
#define CP_STOP 0x04u    /* host -> rig: [] (zero force, latched until RESET) */
#define CP_HELLO 0x05u   /* host -> rig: [] or [version] or [version, rate_hz] */
#define CP_INFO 0x06u    /* rig -> host: see CP_INFO_* */
#define CP_QUERY 0x07u   /* host -> rig: [] */
#define CP_STATUS 0x08u  /* rig -> host: see CP_STATUS_* */

/* CP_INFO payload indices */
#define CP_INFO_VERSION 0
#define CP_INFO_RATE_HZ 1
#define CP_INFO_WATCHDOG_S 2
#define CP_INFO_FORCE_LIMIT_N 3
#define CP_INFO_TRACK_LIMIT_M 4
#define CP_INFO_MAX_RATE_HZ 5
#define CP_INFO_COUNT 6

/* CP_STATUS payload indices */
#define CP_STATUS_T 0
#define CP_STATUS_X 1 /* 1..4: the state, as in STATE */
#define CP_STATUS_FORCE 5
#define CP_STATUS_MODE 6
#define CP_STATUS_FAULTS 7
#define CP_STATUS_INPUTS 8
#define CP_STATUS_CRC_ERRORS 9
#define CP_STATUS_BAD_FRAMES 10
#define CP_STATUS_COMMANDS 11
#define CP_STATUS_WATCHDOG_TRIPS 12
#define CP_STATUS_T_LAST_COMMAND 13
#define CP_STATUS_COUNT 14

typedef struct {
    uint8_t type;
    uint16_t seq;
    uint8_t n_values;
    float values[CP_MAX_VALUES];
} cp_frame;

typedef struct {
    uint8_t buf[CP_FRAME_MAX];
    uint8_t len;
    uint32_t crc_errors;  /* complete frames whose CRC did not match */
    uint32_t bad_headers; /* sync pairs followed by an unknown type or a bad length */
    uint32_t discarded;   /* bytes dropped while resynchronising */
} cp_parser;

/* CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, not reflected, no final XOR ("123456789" -> 0x29B1). */
uint16_t cp_crc16(const uint8_t *data, size_t n);

/* Whether type is one of the eight frame types. */
int cp_frame_type_known(uint8_t type);

void cp_parser_init(cp_parser *p);

/* Append one received byte. Call cp_parser_next until it returns 0 after every byte. */
void cp_parser_push(cp_parser *p, uint8_t byte);

/* 1 and the frame in *out when the buffer holds a complete frame with a good CRC; 0: more bytes needed. */
int cp_parser_next(cp_parser *p, cp_frame *out);

/* Write the frame into out (at least CP_FRAME_MAX bytes); returns its size, 0 if n_values > 16. */
size_t cp_frame_encode(uint8_t type, uint16_t seq, const float *values, uint8_t n_values, uint8_t *out);

/* IEEE-754 float32 <-> 4 little-endian bytes, whatever the host's byte order. */
void cp_put_float(uint8_t *out, float value);
float cp_get_float(const uint8_t *in);

#ifdef __cplusplus
}
#endif

#endif /* CP_FRAME_H */
