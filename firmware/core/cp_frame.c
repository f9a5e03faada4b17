/* cp_frame: CRC, encoder and resynchronising parser of the rig protocol; see cp_frame.h. */
#include "cp_frame.h"

#include <string.h>

uint16_t cp_crc16(const uint8_t *data, size_t n) {
    uint16_t crc = 0xFFFFu;
    uint8_t i;
    while (n--) {
        crc ^= (uint16_t)((uint16_t)(*data++) << 8);
        for (i = 0; i < 8u; ++i)
            crc = (crc & 0x8000u) ? (uint16_t)((uint16_t)(crc << 1) ^ 0x1021u) : (uint16_t)(crc << 1);
    }
    return crc;
}

int cp_frame_type_known(uint8_t type) { return type >= CP_COMMAND && type <= CP_STATUS; }

void cp_put_float(uint8_t *out, float value) {
    uint32_t bits;
    memcpy(&bits, &value, sizeof bits); /* float is IEEE-754 binary32 on every target we build */
    out[0] = (uint8_t)(bits & 0xFFu);
    out[1] = (uint8_t)((bits >> 8) & 0xFFu);
    out[2] = (uint8_t)((bits >> 16) & 0xFFu);
    out[3] = (uint8_t)((bits >> 24) & 0xFFu);
}

float cp_get_float(const uint8_t *in) {
    uint32_t bits = (uint32_t)in[0] | ((uint32_t)in[1] << 8) | ((uint32_t)in[2] << 16) | ((uint32_t)in[3] << 24);
    float value;
    memcpy(&value, &bits, sizeof value);
    return value;
}

size_t cp_frame_encode(uint8_t type, uint16_t seq, const float *values, uint8_t n_values, uint8_t *out) {
    uint8_t i;
    size_t n = (size_t)n_values * 4u;
    uint16_t crc;
    if (n_values > CP_MAX_VALUES) return 0;
    out[0] = CP_SYNC1;
    out[1] = CP_SYNC2;
    out[2] = type;
    out[3] = (uint8_t)(seq & 0xFFu);
    out[4] = (uint8_t)(seq >> 8);
    out[5] = (uint8_t)n;
    for (i = 0; i < n_values; ++i) cp_put_float(out + CP_HEADER_SIZE + 4u * i, values[i]);
    crc = cp_crc16(out + 2, 4u + n);
    out[CP_HEADER_SIZE + n] = (uint8_t)(crc & 0xFFu);
    out[CP_HEADER_SIZE + n + 1u] = (uint8_t)(crc >> 8);
    return CP_HEADER_SIZE + n + CP_CRC_SIZE;
}

void cp_parser_init(cp_parser *p) { memset(p, 0, sizeof *p); }

static void drop(cp_parser *p, uint8_t n, int count) {
    if (n > p->len) n = p->len;
    memmove(p->buf, p->buf + n, (size_t)(p->len - n));
    p->len = (uint8_t)(p->len - n);
    if (count) p->discarded += n;
}

void cp_parser_push(cp_parser *p, uint8_t byte) {
    /* cp_parser_next leaves fewer bytes than one frame, so this never overflows; be safe anyway */
    if (p->len >= CP_FRAME_MAX) drop(p, 1, 1);
    p->buf[p->len++] = byte;
}

int cp_parser_next(cp_parser *p, cp_frame *out) {
    for (;;) {
        uint8_t i = 0, n, k;
        uint16_t crc, received;
        size_t total;
        while (i < p->len && p->buf[i] != CP_SYNC1) ++i;
        if (i) drop(p, i, 1);
        if (p->len < 2u) return 0;
        if (p->buf[1] != CP_SYNC2) {
            drop(p, 1, 1);
            continue;
        }
        if (p->len < CP_HEADER_SIZE) return 0;
        n = p->buf[5];
        if (!cp_frame_type_known(p->buf[2]) || (n & 3u) || n > CP_MAX_PAYLOAD) {
            p->bad_headers++;
            drop(p, 1, 1);
            continue;
        }
        total = CP_HEADER_SIZE + (size_t)n + CP_CRC_SIZE;
        if (p->len < total) return 0;
        crc = cp_crc16(p->buf + 2, 4u + (size_t)n);
        received = (uint16_t)(p->buf[CP_HEADER_SIZE + n] | ((uint16_t)p->buf[CP_HEADER_SIZE + n + 1u] << 8));
        if (crc != received) {
            p->crc_errors++;
            drop(p, 1, 1);
            continue;
        }
        out->type = p->buf[2];
        out->seq = (uint16_t)(p->buf[3] | ((uint16_t)p->buf[4] << 8));
        out->n_values = (uint8_t)(n / 4u);
        for (k = 0; k < out->n_values; ++k) out->values[k] = cp_get_float(p->buf + CP_HEADER_SIZE + 4u * k);
        drop(p, (uint8_t)total, 0);
        return 1;
    }
}
