# The reference firmware: the portable core (core/), its host build (host/) and the Arduino sketch.
#   make host        -> build/rig_host (runs the core against the simulated plant on a pty)
#   make check-core  -> the core alone, strict C99
#   make arduino     -> the core copied into the sketch (arduino/cartpole_rig/src/)
CC ?= cc
CFLAGS ?= -std=c99 -pedantic -Wall -Wextra -Werror -O2
BUILD ?= build
CORE = core/cp_frame.c core/cp_rig.c core/cp_model.c

host: $(BUILD)/rig_host

$(BUILD)/rig_host: $(CORE) host/rig_host.c core/*.h
	mkdir -p $(BUILD)
	$(CC) $(CFLAGS) -Icore $(CORE) host/rig_host.c -o $@ -lm

check-core:
	mkdir -p $(BUILD)
	$(CC) $(CFLAGS) -c core/cp_frame.c -o $(BUILD)/cp_frame.o
	$(CC) $(CFLAGS) -c core/cp_rig.c -o $(BUILD)/cp_rig.o
	$(CC) $(CFLAGS) -c core/cp_model.c -o $(BUILD)/cp_model.o

# the sketch compiles the core from its own src/ folder (the Arduino build's rule)
arduino:
	mkdir -p arduino/cartpole_rig/src
	cp core/*.c core/*.h arduino/cartpole_rig/src/

clean:
	rm -rf $(BUILD) arduino/cartpole_rig/src

.PHONY: host check-core arduino clean
