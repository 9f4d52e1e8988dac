# Host build and unit tests of the firmware's portable core (no ESP32 toolchain needed), the
# virtual ESP32, and the compile check of the ESP-IDF glue against the ESP-IDF v5.5.5 headers.
CC ?= gcc
PYTHON ?= python3
CFLAGS ?= -std=c99 -Wall -Wextra -Werror -O2 -pedantic
BUILD := build
CORE := core/protocol.c core/chamber_core.c core/sensor_codecs.c core/sensors.c
HEADERS := core/protocol.h core/chamber_core.h core/sensor_codecs.h core/sensors.h core/board.h

# The ESP-IDF v5.5.5 headers-only subset (target esp32) next to the repository's checkout, or
# IDF_HEADERS=/path (firmware/README.md, "Compile check").
IDF_HEADERS ?= $(abspath ../../shared/esp-idf)
IDF_SRCS := esp32/main/main.c esp32/main/board_io.c core/protocol.c core/chamber_core.c \
            core/sensor_codecs.c core/sensors.c
IDF_FLAGS := -Wall -Wextra -Werror -Icore -Iesp32/main

.PHONY: test clean virtual idf-check idf-check-selftest
test: $(BUILD)/test_protocol $(BUILD)/test_core $(BUILD)/test_sensor_codecs \
      $(BUILD)/test_sensors $(BUILD)/virtual_esp32
	$(BUILD)/test_protocol test/golden_frames.txt 1000000
	$(BUILD)/test_core
	$(BUILD)/test_sensor_codecs
	$(BUILD)/test_sensors

$(BUILD)/test_%: test/test_%.c $(CORE) $(HEADERS)
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS) -o $@ $< $(CORE) -lm

# the virtual ESP32's plant is config/models.yaml (Table 5), as a generated header
$(BUILD)/plant_model.h: ../config/models.yaml tools/gen_plant_model.py
	@mkdir -p $(BUILD)
	$(PYTHON) tools/gen_plant_model.py $< $@

# the virtual ESP32 (POSIX pty; host only, so not -pedantic C99)
$(BUILD)/virtual_esp32: host/virtual_esp32.c $(BUILD)/plant_model.h $(CORE) $(HEADERS)
	@mkdir -p $(BUILD)
	$(CC) -std=c99 -Wall -Wextra -Werror -O2 -I$(BUILD) -o $@ host/virtual_esp32.c $(CORE) -lm

virtual: $(BUILD)/virtual_esp32

# Every ESP-IDF source, syntax and types against the ESP-IDF v5.5.5 headers for esp32 (host gcc
# -m32 -fsyntax-only with Debian's newlib headers); skipped, saying so, where they are absent.
idf-check:
	@if [ ! -x "$(IDF_HEADERS)/check.sh" ]; then \
	  echo "idf-check: skipped: no ESP-IDF headers at $(IDF_HEADERS) (set IDF_HEADERS=...)"; \
	elif [ ! -d /usr/include/newlib ]; then \
	  echo "idf-check: skipped: Debian's libnewlib-dev is not installed (tools/bootstrap.sh installs it as root)"; \
	else \
	  for f in $(IDF_SRCS); do "$(IDF_HEADERS)/check.sh" $(IDF_FLAGS) $$f || exit 1; done; \
	  for k in $$(grep -o '^CONFIG_[A-Z0-9_]*' esp32/sdkconfig.defaults); do \
	    grep -q "^$$k=\|^# $$k is not set" "$(IDF_HEADERS)/config/sdkconfig" || \
	      { echo "idf-check: esp32/sdkconfig.defaults: $$k is not an ESP-IDF v5.5.5 option" >&2; exit 1; }; \
	  done; \
	  echo "idf-check: $(words $(IDF_SRCS)) files compile against ESP-IDF v5.5.5 (esp32) with -Wall -Wextra -Werror; every sdkconfig.defaults option exists"; \
	  $(MAKE) --no-print-directory idf-check-selftest; \
	fi

# the check must fail on a wrong symbol: the glue with ds18x20_read_scratchpad misspelled
idf-check-selftest:
	@if [ ! -x "$(IDF_HEADERS)/check.sh" ] || [ ! -d /usr/include/newlib ]; then \
	  echo "idf-check-selftest: skipped (no ESP-IDF headers or newlib)"; \
	else \
	  mkdir -p $(BUILD) && sed 's/ds18x20_read_scratchpad(/ds18b20_read_scratchpad(/' \
	    esp32/main/board_io.c > $(BUILD)/wrong_symbol.c && \
	  if "$(IDF_HEADERS)/check.sh" $(IDF_FLAGS) $(BUILD)/wrong_symbol.c 2>$(BUILD)/wrong_symbol.log; then \
	    echo "idf-check-selftest: FAILED: a wrong ESP-IDF symbol compiled" >&2; exit 1; \
	  else \
	    grep -q 'implicit declaration of function .ds18b20_read_scratchpad' $(BUILD)/wrong_symbol.log && \
	    echo "idf-check-selftest: a wrong symbol is refused ($$(grep -c error: $(BUILD)/wrong_symbol.log) error(s))"; \
	  fi; \
	fi

clean:
	rm -rf $(BUILD)
