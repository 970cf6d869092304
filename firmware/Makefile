# The SkinGrip board's firmware for the Arduino Nano (ATmega328P, 16 MHz), built with Debian's
# packages only: gcc-avr, avr-libc and arduino-core-avr (the Arduino AVR core, in
# /usr/share/arduino). The flags are the core's own (its platform.txt, board "nano").
#
#   make -C firmware            build/skingrip_nano.elf and .hex, then the size check
#   make -C firmware size       flash and RAM used against the Nano's limits (fails past them)
#   make -C firmware SAMPLES=16 TIMEOUT_COUNTS=12000 BUILD=build/s16   another reading budget
#   make -C firmware sim        build/nano_sim, the simulator harness (sim/nano_sim.c, libsimavr-dev)
#
# What this builds is what `skingrip firmware flash` writes to a Nano, and what the simulator
# tests run (tests/test_firmware_sim.py).

ARDUINO_DIR ?= /usr/share/arduino/hardware/arduino/avr
CORE := $(ARDUINO_DIR)/cores/arduino
VARIANT := $(ARDUINO_DIR)/variants/eightanaloginputs
BUILD ?= build
MCU := atmega328p
F_CPU := 16000000L
# the Nano's limits (boards.txt: nano.menu.cpu.atmega328.upload.maximum_size / maximum_data_size)
FLASH_MAX := 30720
RAM_MAX := 2048

CC := avr-gcc
CXX := avr-g++
DEFS := -mmcu=$(MCU) -DF_CPU=$(F_CPU) -DARDUINO=10819 -DARDUINO_AVR_NANO -DARDUINO_ARCH_AVR
ifdef SAMPLES
DEFS += -DSKINGRIP_SAMPLES=$(SAMPLES)
endif
ifdef TIMEOUT_COUNTS
DEFS += -DSKINGRIP_TIMEOUT_COUNTS=$(TIMEOUT_COUNTS)L
endif
INC := -I$(CORE) -I$(VARIANT) -Iskingrip_nano
# gcc-avr 5.4's <float.h> lacks DECIMAL_DIG, which the core's WString.cpp uses
CFLAGS := -g -Os -w -std=gnu11 -ffunction-sections -fdata-sections -flto -fno-fat-lto-objects $(DEFS) $(INC)
CXXFLAGS := -g -Os -w -std=gnu++11 -fpermissive -fno-exceptions -ffunction-sections -fdata-sections \
  -fno-threadsafe-statics -Wno-error=narrowing -flto -DDECIMAL_DIG=__DECIMAL_DIG__ $(DEFS) $(INC)
ASFLAGS := -g -x assembler-with-cpp -flto $(DEFS) $(INC)
LDFLAGS := -w -Os -g -flto -fuse-linker-plugin -Wl,--gc-sections -mmcu=$(MCU)

CORE_C := $(wildcard $(CORE)/*.c)
CORE_CPP := $(wildcard $(CORE)/*.cpp)
CORE_S := $(wildcard $(CORE)/*.S)
CORE_OBJ := $(patsubst $(CORE)/%,$(BUILD)/core/%.o,$(CORE_C) $(CORE_CPP) $(CORE_S))

all: $(BUILD)/skingrip_nano.hex size

$(BUILD)/core/%.c.o: $(CORE)/%.c
	@mkdir -p $(dir $@)
	$(CC) -c $(CFLAGS) $< -o $@
$(BUILD)/core/%.cpp.o: $(CORE)/%.cpp
	@mkdir -p $(dir $@)
	$(CXX) -c $(CXXFLAGS) $< -o $@
$(BUILD)/core/%.S.o: $(CORE)/%.S
	@mkdir -p $(dir $@)
	$(CC) -c $(ASFLAGS) $< -o $@
$(BUILD)/core.a: $(CORE_OBJ)
	avr-gcc-ar rcs $@ $^

# the sketch as the Arduino IDE compiles it: Arduino.h first (the sketch declares before use)
$(BUILD)/skingrip_nano.cpp: skingrip_nano/skingrip_nano.ino skingrip_nano/charge_time.h
	@mkdir -p $(BUILD)
	printf '#include <Arduino.h>\n#line 1 "skingrip_nano.ino"\n' > $@
	cat skingrip_nano/skingrip_nano.ino >> $@
$(BUILD)/skingrip_nano.cpp.o: $(BUILD)/skingrip_nano.cpp
	$(CXX) -c $(CXXFLAGS) $< -o $@
$(BUILD)/skingrip_nano.elf: $(BUILD)/skingrip_nano.cpp.o $(BUILD)/core.a
	$(CC) $(LDFLAGS) -o $@ $< $(BUILD)/core.a -lm
$(BUILD)/skingrip_nano.hex: $(BUILD)/skingrip_nano.elf
	avr-objcopy -O ihex -R .eeprom $< $@

# flash = .text + .data (the data's initial values live in flash); RAM = .data + .bss
size: $(BUILD)/skingrip_nano.elf
	@avr-size -A $< | awk -v fmax=$(FLASH_MAX) -v rmax=$(RAM_MAX) ' \
	  $$1 == ".text" { t = $$2 } $$1 == ".data" { d = $$2 } $$1 == ".bss" { b = $$2 } \
	  END { printf "flash %d of %d bytes, RAM %d of %d bytes (static)\n", t + d, fmax, d + b, rmax; \
	        if (t + d > fmax || d + b > rmax) { print "firmware too large for the Arduino Nano" > "/dev/stderr"; exit 1 } }'

# the simulator harness on Debian's libsimavr; its pkg-config file names libelf, which is not
# needed here: the include path and the library are given directly
sim: $(BUILD)/nano_sim
$(BUILD)/nano_sim: sim/nano_sim.c
	@mkdir -p $(BUILD)
	cc -O2 -Wall -Wextra -I/usr/include/simavr -o $@ $< -lsimavr -lm

clean:
	rm -rf $(BUILD)

.PHONY: all size sim clean
