# controller_c — the fixed-rate control code that runs on the target (every src/*.c is in SRCS),
# built two ways:
#   make host      libpiezoctl_f32.a / libpiezoctl_f64.a for the host (gcc)
#   make arm       the same sources for a Cortex-M4F (arm-none-eabi-gcc), with a size report
#
# Variables (override on the command line):
#   CC          host compiler                      (default: cc)
#   ARM_PREFIX  cross toolchain prefix             (default: arm-none-eabi-)
#   ARCH_FLAGS  target CPU/FPU flags               (default: Cortex-M4F, hard float)
#   BUILD       output directory                   (default: build)
# Host-only C (the batch engine, the real-time loop) lives in host_py/csrc; its strict-flag
# build is `make -C host_py/csrc`.
CC ?= cc
ARM_PREFIX ?= arm-none-eabi-
ARCH_FLAGS ?= -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard
BUILD ?= build

SRCS := $(sort $(wildcard src/*.c))
HDRS := $(wildcard include/pz/*.h) $(wildcard src/*.h)
WARN := -Wall -Wextra -Werror -Wshadow -Wconversion -Wno-sign-conversion
CSTD := -std=c11
HOST_CFLAGS := $(CSTD) $(WARN) -O2 -fPIC -Iinclude
# -fno-math-errno lets sqrtf become one VSQRT instruction; no libm is needed.
ARM_CFLAGS := $(CSTD) $(WARN) -Os -ffreestanding -fno-math-errno -ffunction-sections \
              -fdata-sections $(ARCH_FLAGS) -Iinclude

.PHONY: all host arm clean
all: host

host: $(BUILD)/host/libpiezoctl_f32.a $(BUILD)/host/libpiezoctl_f64.a

$(BUILD)/host/f32/%.o: src/%.c $(HDRS)
	@mkdir -p $(dir $@)
	$(CC) $(HOST_CFLAGS) -c $< -o $@
$(BUILD)/host/f64/%.o: src/%.c $(HDRS)
	@mkdir -p $(dir $@)
	$(CC) $(HOST_CFLAGS) -DPZ_REAL_DOUBLE -c $< -o $@
$(BUILD)/host/libpiezoctl_f32.a: $(SRCS:src/%.c=$(BUILD)/host/f32/%.o)
	$(AR) rcs $@ $^
$(BUILD)/host/libpiezoctl_f64.a: $(SRCS:src/%.c=$(BUILD)/host/f64/%.o)
	$(AR) rcs $@ $^

$(BUILD)/arm/%.o: src/%.c $(HDRS)
	@mkdir -p $(dir $@)
	$(ARM_PREFIX)gcc $(ARM_CFLAGS) -c $< -o $@
$(BUILD)/arm/libpiezoctl_cm4f.a: $(SRCS:src/%.c=$(BUILD)/arm/%.o)
	$(ARM_PREFIX)ar rcs $@ $^

arm: $(BUILD)/arm/libpiezoctl_cm4f.a
	@echo "Cortex-M4F object sizes (text = flash code, data+bss = RAM):"
	@$(ARM_PREFIX)size -t $(SRCS:src/%.c=$(BUILD)/arm/%.o)

clean:
	rm -rf $(BUILD)
