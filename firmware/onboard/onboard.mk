# The on-board policy firmware (docs/onboard.md): the policy and the float cart-pole model on the chip.
# Python builds and runs it (cartpole_lab.onboard, `cartpole-lab onboard POLICY`); by hand:
#   cartpole-lab export lqr --format c --target avr --out /tmp/p      (cartpole_policy.{h,c})
#   python -c "from cartpole_lab.onboard import *; import pathlib; \
#     pathlib.Path('/tmp/p/onboard_episodes.h').write_text(episodes_header(initial_states(3), Plant()))"
#   make -C firmware -f onboard/onboard.mk onboard POLICY=/tmp/p     -> /tmp/p/onboard.elf
#   make -C firmware -f onboard/onboard.mk onboard-sim               -> build/onboard_sim (simavr harness)
#   build/onboard_sim /tmp/p/onboard.elf uart.bin cycles.txt         (stream and cycles per call)
AVR_CC ?= avr-gcc
AVR_SIZE ?= avr-size
CC ?= cc
BUILD ?= build
MCU ?= atmega328p
F_CPU ?= 16000000UL
ONBOARD_BAUD ?= 1000000UL
ONBOARD_CFLAGS = -std=c99 -pedantic -Wall -Wextra -Werror -Os -mmcu=$(MCU) -DF_CPU=$(F_CPU) \
	-DONBOARD_BAUD=$(ONBOARD_BAUD)

onboard:
	@test -n "$(POLICY)" || { echo "onboard: POLICY=DIR (cartpole_policy.{h,c} and onboard_episodes.h) is needed"; exit 2; }
	$(AVR_CC) $(ONBOARD_CFLAGS) -I$(POLICY) -Icore onboard/onboard_main.c core/cp_model.c \
		$(POLICY)/cartpole_policy.c -o $(POLICY)/onboard.elf -lm
	$(AVR_SIZE) $(POLICY)/onboard.elf

onboard-sim: $(BUILD)/onboard_sim

$(BUILD)/onboard_sim: onboard/onboard_sim.c
	mkdir -p $(BUILD)
	$(CC) -O2 -Wall -Wextra -Werror $< -o $@ -lsimavr -lelf

.PHONY: onboard onboard-sim
