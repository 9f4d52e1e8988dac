# Host build and unit tests of the firmware's portable core (no ESP32 toolchain needed).
CC ?= gcc
CFLAGS ?= -std=c99 -Wall -Wextra -Werror -O2 -pedantic
BUILD := build
CORE := core/protocol.c core/chamber_core.c core/sensor_codecs.c
HEADERS := core/protocol.h core/chamber_core.h core/sensor_codecs.h

.PHONY: test clean virtual
test: $(BUILD)/test_protocol $(BUILD)/test_core $(BUILD)/test_sensor_codecs $(BUILD)/virtual_esp32
	$(BUILD)/test_protocol test/golden_frames.txt 1000000
	$(BUILD)/test_core
	$(BUILD)/test_sensor_codecs

$(BUILD)/test_protocol: test/test_protocol.c $(CORE) $(HEADERS)
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS) -o $@ test/test_protocol.c $(CORE) -lm

$(BUILD)/test_core: test/test_core.c $(CORE) $(HEADERS)
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS) -o $@ test/test_core.c $(CORE) -lm

$(BUILD)/test_sensor_codecs: test/test_sensor_codecs.c $(CORE) $(HEADERS)
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS) -o $@ test/test_sensor_codecs.c $(CORE) -lm

# the virtual ESP32 (POSIX pty; host only, so not -pedantic C99)
$(BUILD)/virtual_esp32: host/virtual_esp32.c $(CORE) $(HEADERS)
	@mkdir -p $(BUILD)
	$(CC) -std=c99 -Wall -Wextra -Werror -O2 -o $@ host/virtual_esp32.c $(CORE) -lm

virtual: $(BUILD)/virtual_esp32

clean:
	rm -rf $(BUILD)
