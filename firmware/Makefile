# armctl reference board firmware (ATmega2560) and its simavr harness.
#   make                 firmware (115200 baud), the 1 Mbaud and hang-test builds, the harness
#   make BAUD=1000000    the default build at 1,000,000 baud instead
#   make EXTRA=-DX=Y     override a src/config.h value (e.g. -DOVERPRESSURE_TRIP=0)
#   make size            flash and RAM use (avr-size)
#   make header          regenerate src/wire_protocol.h from armctl/wire/protocol.py
# Needs Debian's gcc-avr, avr-libc, and for the harness libsimavr-dev and libelf-dev.

MCU      := atmega2560
F_CPU    := 16000000UL
BAUD     ?= 115200
BUILD    := build
SRC      := $(wildcard src/*.c)
HDR      := $(wildcard src/*.h)
CC_AVR   := avr-gcc
OBJCOPY  := avr-objcopy
AVRSIZE  := avr-size
AVRFLAGS := -mmcu=$(MCU) -DF_CPU=$(F_CPU) -O2 -std=gnu11 -Wall -Wextra -Werror \
            -ffunction-sections -fdata-sections -Wl,--gc-sections $(EXTRA)
HOSTCC   ?= cc
SIMFLAGS := -O2 -std=gnu11 -Wall -Wextra -I/usr/include/simavr
SIMLIBS  := -lsimavr -lelf -lm
PYTHON   ?= python3

ELF      := $(BUILD)/armctl-board.elf
ELF_1M   := $(BUILD)/armctl-board-1m.elf
ELF_HANG := $(BUILD)/armctl-board-hang.elf
HARNESS  := $(BUILD)/armctl-board-sim

all: $(ELF) $(ELF:.elf=.hex) $(ELF_1M) $(ELF_1M:.elf=.hex) $(ELF_HANG) $(HARNESS)

$(ELF): $(SRC) $(HDR) | $(BUILD)
	$(CC_AVR) $(AVRFLAGS) -DBAUD=$(BAUD)UL -o $@ $(SRC)

$(ELF_1M): $(SRC) $(HDR) | $(BUILD)
	$(CC_AVR) $(AVRFLAGS) -DBAUD=1000000UL -o $@ $(SRC)

$(ELF_HANG): $(SRC) $(HDR) | $(BUILD)
	$(CC_AVR) $(AVRFLAGS) -DBAUD=$(BAUD)UL -DHANG_TEST=1 -o $@ $(SRC)

%.hex: %.elf
	$(OBJCOPY) -O ihex -R .eeprom -R .fuse -R .lock -R .signature $< $@

$(HARNESS): $(wildcard sim/*.c) $(wildcard sim/*.h) | $(BUILD)
	$(HOSTCC) $(SIMFLAGS) -o $@ $(filter %.c,$^) $(SIMLIBS)

$(BUILD):
	mkdir -p $@

size: $(ELF)
	$(AVRSIZE) -C --mcu=$(MCU) $(ELF)

header:
	cd .. && $(PYTHON) -m armctl.wire.cheader > firmware/src/wire_protocol.h

clean:
	rm -rf $(BUILD)

.PHONY: all size header clean
