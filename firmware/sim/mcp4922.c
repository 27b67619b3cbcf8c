#include "mcp4922.h"

void mcp4922_init(mcp4922_bus *b, double vref, mcp4922_update cb, void *ctx) {
    b->vref = vref;
    b->selected = -1;
    b->nbytes = 0;
    b->on_update = cb;
    b->ctx = ctx;
}

double mcp4922_volts(double vref, uint16_t word) {
    if (!(word & 0x1000)) return 0.0; /* shut down: high impedance, the pull-down wins */
    double gain = (word & 0x2000) ? 1.0 : 2.0;
    double v = vref * (double)(word & 0x0FFF) / 4096.0 * gain;
    return v > vref ? vref : v; /* 2x gain cannot exceed the supply (VDD = VREF = 5 V) */
}

void mcp4922_cs(mcp4922_bus *b, int chip, int level) {
    if (!level) {
        b->selected = chip;
        b->nbytes = 0;
        return;
    }
    if (b->selected != chip) return;
    if (b->nbytes == 2) {
        uint16_t w = (uint16_t)(b->bytes[0] << 8 | b->bytes[1]);
        b->on_update(b->ctx, chip * 2 + ((w >> 15) & 1), mcp4922_volts(b->vref, w));
    }
    b->selected = -1;
}

void mcp4922_byte(mcp4922_bus *b, uint8_t byte) {
    if (b->selected < 0) return;
    if (b->nbytes < 2) b->bytes[b->nbytes] = byte;
    b->nbytes++; /* more than 16 bits: not a valid write, ignored at CS high */
}
