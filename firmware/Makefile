# The reference firmware: the portable core (core/), its host build (host/), the bare ATmega328P
# build (avr/), the Cortex-M4 build of the core, the simavr runner (sim/) and the Arduino sketch.
#
#   make host        -> build/rig_host            the core against the simulated plant on a pty
#   make check-core  -> the core alone, strict C99, with the system compiler
#   make avr         -> build/avr/rig_uno.elf/.hex the ATmega328P firmware (real sensors and motor)
#   make avr-sim     -> build/avr/rig_uno_sim.elf the same with the cart-pole model in the firmware
#   make arm         -> build/arm/*.o, libcp_core.a the core for a Cortex-M4 (hard float)
#   make sim         -> build/cp_simavr            the simavr runner (libsimavr + uart_pty)
#   make size        -> flash and RAM of the avr, avr-sim and arm builds against the budgets
#                       (exit 2 when one is over)
#   make flash PORT=/dev/ttyACM0 -> avrdude writes rig_uno.hex to an Uno (optiboot, 115200)
#   make arduino     -> the core copied into the sketch (arduino/cartpole_rig/src/)
#   make all         -> host avr avr-sim arm sim
#
# Variables: BUILD (build), BAUD (250000; refused when the 16 MHz clock cannot make it within 2%),
# PLANT_HZ (250: the in-firmware plant's step rate, a divisor of 1000), WATCHDOG_S (0: five
# periods of the rate, at least 50 ms; else fixed, seconds), FLASH_BUDGET and
# RAM_BUDGET (the budgets `size` checks). Every build is warnings-as-errors.
CC ?= cc
CFLAGS ?= -std=c99 -pedantic -Wall -Wextra -Werror -O2
BUILD ?= build
CORE = core/cp_frame.c core/cp_rig.c core/cp_model.c
HEADERS = core/cp_frame.h core/cp_rig.h core/cp_model.h
STRICT = -std=c99 -pedantic -Wall -Wextra -Werror

# ---- ATmega328P (Arduino Uno: 16 MHz, 32 KB flash with a 0.5 KB bootloader, 2 KB SRAM) ---------
AVR_CC ?= avr-gcc
AVR_OBJCOPY ?= avr-objcopy
AVR_SIZE ?= avr-size
MCU = atmega328p
F_CPU = 16000000
BAUD ?= 250000
PLANT_HZ ?= 250
WATCHDOG_S ?= 0
AVR_CFLAGS = -mmcu=$(MCU) -DF_CPU=$(F_CPU)UL -DBAUD=$(BAUD)UL -DCP_WATCHDOG_S=$(WATCHDOG_S) $(STRICT) -Os \
	-ffunction-sections -fdata-sections
AVR_LDFLAGS = -mmcu=$(MCU) -Wl,--gc-sections
UNO_FLASH = 32768
UNO_BOOTLOADER = 512
UNO_RAM = 2048
# The rig firmware's own budget: at most 12 KB of flash and 768 B of static RAM, so that a policy
# compiled in beside it (firmware/onboard) keeps at least 19.5 KB of flash and the stack 1.25 KB.
FLASH_BUDGET ?= 12288
RAM_BUDGET ?= 768

# The USART's error at BAUD: UBRR in the normal (16x) and double-speed (8x) modes, the closer one.
BAUD_ERROR = $(shell awk -v f=$(F_CPU) -v b='$(BAUD)' 'BEGIN { \
	if (b !~ /^[0-9]+$$/ || b + 0 <= 0) { print "BAUD=" b ": expected a positive whole number of baud"; exit } \
	best = -1; \
	for (m = 16; m >= 8; m -= 8) { u = int(f / (m * b) + 0.5) - 1; if (u < 0) u = 0; if (u > 4095) continue; \
		a = f / (m * (u + 1)); e = (a - b) / b; if (e < 0) e = -e; \
		if (best < 0 || e < best) { best = e; ba = a; bu = u; bm = m } } \
	if (best < 0 || best > 0.02) printf "BAUD=%s: the ATmega328P at 16 MHz makes %.0f baud (UBRR %d, %s), %.2f%% off; the limit is 2%% (take 250000, 500000, 1000000, 76800, 57600 or 38400)", \
		b, ba, bu, bm == 8 ? "U2X" : "normal speed", 100 * best }')
check_baud = $(if $(strip $(BAUD_ERROR)),$(error firmware: $(BAUD_ERROR)))
check_watchdog = $(if $(shell echo '$(WATCHDOG_S)' | grep -Ex '[0-9]+(\.[0-9]*)?'),,$(error \
	firmware: WATCHDOG_S=$(WATCHDOG_S): expected a non-negative number of seconds (0: five periods)))
check_plant_hz = $(if $(filter 1 2 4 5 8 10 20 25 40 50 100 125 200 250 500 1000,$(PLANT_HZ)),,$(error \
	firmware: PLANT_HZ=$(PLANT_HZ): expected a divisor of the 1000 Hz tick (e.g. 250, 500, 1000)))

# ---- Cortex-M4 (hard float) ------------------------------------------------------------------
ARM_CC ?= arm-none-eabi-gcc
ARM_AR ?= arm-none-eabi-ar
ARM_SIZE ?= arm-none-eabi-size
ARM_CFLAGS = -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16 $(STRICT) -Os \
	-ffunction-sections -fdata-sections

# ---- the simavr runner -----------------------------------------------------------------------
PKG_CONFIG ?= pkg-config
SIM_CFLAGS = -std=gnu11 -O2 -Wall -Wextra -Werror \
	$(patsubst -I%,-isystem %,$(shell $(PKG_CONFIG) --cflags simavr simavrparts 2>/dev/null))
SIM_LIBS = $(or $(shell $(PKG_CONFIG) --libs simavr simavrparts 2>/dev/null),-lsimavr -lsimavrparts) \
	-lelf -lpthread -lutil

KNOWN_TARGETS = host check-core avr avr-sim arm sim size size-table flash arduino all clean

host: $(BUILD)/rig_host

all: host avr avr-sim arm sim

$(BUILD)/rig_host: $(CORE) host/rig_host.c $(HEADERS)
	mkdir -p $(BUILD)
	$(CC) $(CFLAGS) -Icore $(CORE) host/rig_host.c -o $@ -lm

check-core:
	mkdir -p $(BUILD)
	$(CC) $(CFLAGS) -c core/cp_frame.c -o $(BUILD)/cp_frame.o
	$(CC) $(CFLAGS) -c core/cp_rig.c -o $(BUILD)/cp_rig.o
	$(CC) $(CFLAGS) -c core/cp_model.c -o $(BUILD)/cp_model.o

avr: $(BUILD)/avr/rig_uno.elf $(BUILD)/avr/rig_uno.hex

avr-sim: $(BUILD)/avr/rig_uno_sim.elf

# the ELFs depend on the settings they were built with (a new BAUD or PLANT_HZ rebuilds them)
$(BUILD)/avr/settings-$(BAUD)-$(PLANT_HZ)-$(WATCHDOG_S):
	$(check_baud)
	$(check_plant_hz)
	$(check_watchdog)
	mkdir -p $(BUILD)/avr
	rm -f $(BUILD)/avr/settings-*
	touch $@

$(BUILD)/avr/rig_uno.elf: $(CORE) avr/rig_avr.c $(HEADERS) $(BUILD)/avr/settings-$(BAUD)-$(PLANT_HZ)-$(WATCHDOG_S)
	$(check_baud)
	$(AVR_CC) $(AVR_CFLAGS) -Icore $(CORE) avr/rig_avr.c $(AVR_LDFLAGS) -o $@ -lm

$(BUILD)/avr/rig_uno_sim.elf: $(CORE) avr/rig_avr.c $(HEADERS) $(BUILD)/avr/settings-$(BAUD)-$(PLANT_HZ)-$(WATCHDOG_S)
	$(check_baud)
	$(check_plant_hz)
	$(AVR_CC) $(AVR_CFLAGS) -DCP_PLANT_MODEL -DCP_PLANT_HZ=$(PLANT_HZ)UL -Icore $(CORE) avr/rig_avr.c \
		$(AVR_LDFLAGS) -o $@ -lm

$(BUILD)/avr/rig_uno.hex: $(BUILD)/avr/rig_uno.elf
	$(AVR_OBJCOPY) -O ihex -R .eeprom $< $@

ARM_OBJS = $(patsubst core/%.c,$(BUILD)/arm/%.o,$(CORE))

arm: $(BUILD)/arm/libcp_core.a

$(BUILD)/arm/%.o: core/%.c $(HEADERS)
	mkdir -p $(BUILD)/arm
	$(ARM_CC) $(ARM_CFLAGS) -c $< -o $@

$(BUILD)/arm/libcp_core.a: $(ARM_OBJS)
	rm -f $@
	$(ARM_AR) rcs $@ $^

sim: $(BUILD)/cp_simavr

$(BUILD)/cp_simavr: sim/cp_simavr.c
	mkdir -p $(BUILD)
	$(CC) $(SIM_CFLAGS) $< -o $@ $(SIM_LIBS)

# Flash = text + data, static RAM = data + bss (what avr-size and arm-none-eabi-size print).
# The AVR images must fit the Uno (flash less the bootloader, SRAM) and the budgets above.
SIZE_ERROR = $(shell for elf in $(BUILD)/avr/rig_uno.elf $(BUILD)/avr/rig_uno_sim.elf; do \
	$(AVR_SIZE) -B $$elf | awk -v n=$$(basename $$elf) -v fb=$(FLASH_BUDGET) -v rb=$(RAM_BUDGET) \
		-v uf=$$(( $(UNO_FLASH) - $(UNO_BOOTLOADER) )) -v ur=$(UNO_RAM) 'NR == 2 { \
		f = $$1 + $$2; r = $$2 + $$3; \
		if (f > uf) printf "%s needs %d B of flash; the Uno has %d (32 KB less the bootloader)\n", n, f, uf; \
		else if (r > ur) printf "%s needs %d B of static RAM; the Uno has %d\n", n, r, ur; \
		else if (f > fb) printf "%s needs %d B of flash; the budget is FLASH_BUDGET=%d\n", n, f, fb; \
		else if (r > rb) printf "%s needs %d B of static RAM; the budget is RAM_BUDGET=%d\n", n, r, rb }'; \
	done | head -n 1)

size-table: avr avr-sim arm
	@printf '%-28s %8s %8s %8s %10s %10s\n' build text data bss flash ram
	@for elf in $(BUILD)/avr/rig_uno.elf $(BUILD)/avr/rig_uno_sim.elf; do \
		$(AVR_SIZE) -B $$elf | awk -v n=$$(basename $$elf) 'NR == 2 { \
			printf "%-28s %8d %8d %8d %10d %10d\n", "avr " n, $$1, $$2, $$3, $$1 + $$2, $$2 + $$3 }'; \
	done
	@$(ARM_SIZE) -B $(ARM_OBJS) | awk 'NR > 1 { t += $$1; d += $$2; b += $$3 } END { \
		printf "%-28s %8d %8d %8d %10d %10d\n", "arm core (cp_*.o)", t, d, b, t + d, d + b }'

size: size-table
	$(if $(strip $(SIZE_ERROR)),$(error firmware: $(SIZE_ERROR)))
	@echo "within budget: flash <= $(FLASH_BUDGET) B, static RAM <= $(RAM_BUDGET) B (Uno: $$(( $(UNO_FLASH) - $(UNO_BOOTLOADER) )) B flash after the bootloader, $(UNO_RAM) B SRAM)"

PORT ?= /dev/ttyACM0
flash: $(BUILD)/avr/rig_uno.hex
	avrdude -p $(MCU) -c arduino -P $(PORT) -b 115200 -D -U flash:w:$<:i

# the sketch compiles the core from its own src/ folder (the Arduino build's rule)
arduino:
	mkdir -p arduino/cartpole_rig/src
	cp core/*.c core/*.h arduino/cartpole_rig/src/

clean:
	rm -rf $(BUILD) arduino/cartpole_rig/src

# any other goal: one line naming the known ones (files the rules above need are left alone)
Makefile: ;
core/% avr/% sim/% host/%: ;
%:
	$(error firmware: unknown target '$@'; the targets are $(KNOWN_TARGETS))

.PHONY: host check-core avr avr-sim arm sim size size-table flash arduino all clean
