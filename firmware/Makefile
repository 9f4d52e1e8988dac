# Host build and unit tests of the firmware's portable core (no ESP32 toolchain needed).
CC ?= gcc
CFLAGS ?= -std=c99 -Wall -Wextra -Werror -O2 -pedantic
BUILD := build

.PHONY: test clean
test: $(BUILD)/test_protocol
	$(BUILD)/test_protocol test/golden_frames.txt 1000000

$(BUILD)/test_protocol: test/test_protocol.c core/protocol.c core/protocol.h
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS) -o $@ test/test_protocol.c core/protocol.c

clean:
	rm -rf $(BUILD)
