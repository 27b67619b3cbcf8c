/* Three MCP4922 dual DACs on one SPI bus: each 16-bit write (MSB first, CS low for the
 * two bytes, latched when CS rises) is decoded to a channel (chip x 2 + A/B) and volts:
 * Vout = VREF x code / 4096 x gain, 0 V when SHDN is 0. */
#ifndef ARMCTL_SIM_MCP4922_H
#define ARMCTL_SIM_MCP4922_H
#include <stdint.h>

#define MCP4922_CHIPS 3

typedef void (*mcp4922_update)(void *ctx, int channel, double volts);

typedef struct {
    double vref;
    int selected; /* chip with CS low, -1 none */
    int nbytes;
    uint8_t bytes[2];
    mcp4922_update on_update;
    void *ctx;
} mcp4922_bus;

void mcp4922_init(mcp4922_bus *b, double vref, mcp4922_update cb, void *ctx);
void mcp4922_cs(mcp4922_bus *b, int chip, int level);
void mcp4922_byte(mcp4922_bus *b, uint8_t byte);
double mcp4922_volts(double vref, uint16_t word);

#endif
