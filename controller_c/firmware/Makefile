# piezoctl firmware: the controller_c sources on a Cortex-M4F, in the style of
# libopencm3's rules.mk (documented variables, quiet rules, V=1 for full commands).
#
#   make                        mps2-an386 (QEMU) images + size report
#   make BOARD=stm32f407        the same for an STM32F407 @ 168 MHz (USART2, DAC1)
#   make qemu-selftest          boot the self-test in QEMU (semihosting exit code)
#   make qemu                   boot the control firmware in QEMU, UART0 on TCP $(QEMU_PORT)
#                               (the lockstep remote `run --remote firmware:`; no front end)
#   make qemu-servo             the servo image in QEMU with the emulator bridge as its
#                               front end (tools/qemu_servo.py): `piezoctl target info/run
#                               --port socket://127.0.0.1:$(QEMU_PORT)` by hand
#   make hil-qemu               the HIL test: firmware in QEMU as the controller of the
#                               emulated plant, vs the host controller (tests/firmware)
#   make hil-servo              the loop on the target in QEMU, the emulator bridge as its
#                               analog front end (python -m piezoctl.engines.hil_servo): ../../runs/hil_servo
#   make hil-daq                the host C loop <-> the DAQ image in QEMU <-> the emulator
#                               bridge (tools/hil_daq.py): ../../runs/hil_daq
#   make flash BOARD=stm32f407  program the real board (pyocd, or FLASHER=openocd)
#   make clean
#
# Images (in $(BUILD)):
#   piezoctl_fw.elf        the control loop: observer + ICSMC in the SysTick ISR at RATE_HZ,
#                          protocol v1 (COBS + CRC-16 frames) on the UART
#   piezoctl_selftest.elf  self-test + step benchmark, exits through semihosting
#   piezoctl_daq.elf       the DAQ role (daq.c): the MCU as the host loop's bench (Measurement
#                          per sample, VoltageCommand to the DAC, watchdog), with the servo
#                          and co-processor roles in the same image (docs/firmware.md "DAQ")
#   piezoctl_daqbench.elf  the DAQ sample ISR's instruction count (semihosting)
#
# Variables (override on the command line):
#   BOARD          mps2-an386 | stm32f407                         (default: mps2-an386)
#   RATE_HZ        control rate (multiple of 1000); Ts in params_gen.h (default: 10000)
#   WATCHDOG_MS    default watchdog time [ms] (ParamSet WATCHDOG_MS) (default: 20, the protocol's)
#   CONTROLLER     controller preset (config/controllers) or path  (default: icsmc_paper)
#   OBSERVER       observer preset (config/observers) or path      (default: paper_kalman)
#   UART_BAUD      link baud rate (board default if empty)
#   OPT            optimisation level                             (default: -Os, as `make arm`)
#   HOT_OPT        extra flags for HOT_FILES, the per-step code where unrolling pays: the
#                  observer's fixed 4x3 loops go from ~790 to ~530 instructions for +1.9 KB
#                  flash; -O3 (issue 21.4) another ~60 off the servo ISR
#                  (default: -O3 -funroll-loops; empty = OPT)
#   HOT_FILES      controller objects compiled with HOT_OPT (default: pz_observer.o pz_mrc.o
#                  pz_icsmc.o: the servo ISR's law and estimator; pz_ilc.o stays -Os, its
#                  loop is shorter so)
#   FW_HOT_FILES   firmware objects compiled with HOT_OPT (default: servo.o recorder.o wave.o;
#                  with the two above and -O3 the servo ISR (icsmc_ff + learning) ~145
#                  instructions shorter a sample, docs/learning.md "ISR budget at 50 kHz")
#   STACK_SIZE     bytes reserved for the main stack             (default: 4096)
#   PREFIX         cross toolchain prefix                         (default: arm-none-eabi-)
#   PYTHON         interpreter with piezoctl (python -m piezoctl.firmware_defaults, hil-qemu)
#                  (default: ../../.venv/bin/python if present, else python3)
#   QEMU           QEMU binary                                    (default: qemu-system-arm)
#   QEMU_PORT      TCP port on 127.0.0.1 for `make qemu` / `make qemu-servo` (default: 4321)
#   SERVO_EXPERIMENT  the plant the qemu-servo bridge emulates (default: the paper experiment)
#   HIL_DURATION   seconds of the paper experiment in hil-qemu     (default: 3)
#   FRONTEND       stm32f407 front end: internal (its 12-bit ADC + DAC1) or spi (AD7606-class
#                  16-bit ADC + AD5781-class 18-bit DAC on SPI + DMA, docs/board.md)
#                                                                 (default: internal)
#   DAQ_DAC_BITS   DAC bits of the DAQ image (default: 16 on mps2-an386, the bridge's wire
#                  limit; 18 with FRONTEND=spi)
#   DAQ_WAIT_MS    DAQ image on mps2-an386: dead-peer bound per command (default 10000)
#   PROFILE        FRONTEND=spi: the first power-on profile, checked against the front end
#                  by tools/board_profile.py (a refused one stops the build) and compiled in
#                  as the boot limits (default: ../../config/board/first_power_on.toml)
#   FLASHER        pyocd | openocd                                (default: pyocd)
#   V              1 = print the full commands
#
# Flags: the controller sources get exactly the `arm` target's flags of ../Makefile
# (-std=c11 -Os -ffreestanding -fno-math-errno, Cortex-M4F hard float); -std=c11 keeps
# -ffp-contract=off, so no multiply-add is fused and float32 results match the host build.

BOARD ?= mps2-an386
RATE_HZ ?= 10000
WATCHDOG_MS ?=
CONTROLLER ?= icsmc_paper
OBSERVER ?= paper_kalman
UART_BAUD ?=
OPT ?= -Os
HOT_OPT ?= -O3 -funroll-loops
HOT_FILES ?= pz_observer.o pz_mrc.o pz_icsmc.o
FW_HOT_FILES ?= servo.o recorder.o wave.o
STACK_SIZE ?= 4096
PREFIX ?= arm-none-eabi-
VENV_PY := $(wildcard $(abspath ../../.venv/bin/python))
PYTHON ?= $(if $(VENV_PY),$(VENV_PY),python3)
HIL_DURATION ?= 3
QEMU ?= qemu-system-arm
QEMU_PORT ?= 4321
FLASHER ?= pyocd

# One row per board: board/board_<src>.c and board/frontend_<src>.c, the linker script, the
# vector table's IRQ count, the recorder ring [32-bit words], the front end's ADC bits.
BOARD_ROW_mps2-an386 := mps2 mps2_an386 32 524288 16
BOARD_ROW_stm32f407 := stm32f4 stm32f407 82 24576 12
FRONTEND ?= internal
ifeq ($(filter internal spi,$(FRONTEND)),)
  $(error FRONTEND must be internal or spi (spi: BOARD=stm32f407 only), got '$(FRONTEND)')
endif
ifeq ($(BOARD)-$(FRONTEND),mps2-an386-spi)
  $(error FRONTEND=spi is the STM32F407 board kit: use BOARD=stm32f407)
endif
ifeq ($(BOARD)-$(FRONTEND),stm32f407-spi)
  BOARD_ROW_stm32f407 := stm32f4 stm32f407 82 24576 16
endif
BOARD_ROW := $(BOARD_ROW_$(BOARD))
ifeq ($(BOARD_ROW),)
  $(error BOARD must be mps2-an386 or stm32f407, got '$(BOARD)')
endif
BOARD_SRC := board/board_$(word 1,$(BOARD_ROW)).c
FE_SRC := board/frontend_$(word 1,$(BOARD_ROW))$(if $(filter spi,$(FRONTEND)),_spi).c
LDSCRIPT := $(word 2,$(BOARD_ROW)).ld
NUM_IRQ := $(word 3,$(BOARD_ROW))
REC_WORDS ?= $(word 4,$(BOARD_ROW))
FE_BITS ?= $(word 5,$(BOARD_ROW))
# the learning feedforward's longest period in samples (its cos / sin table: 8 bytes a sample,
# in the STM32F407's 64 KB CCM): 5000 = a 10 Hz scan at 50 kHz
ILC_N_MAX ?= 5000
# the reference feedforward's table in rows (20 bytes a row): 4096 on mps2-an386 (plain RAM;
# a 10 Hz sine at 10 kHz: a smoothed first period, then one period); on the STM32F407 its
# SRAM holds the recorder ring, so the table is in the CCM next to the learning's 40 KB:
# 1100 rows (22 KB; 64 before, in SRAM)
FF_N_MAX ?= $(if $(filter stm32f407,$(BOARD)),1100,4096)
FF_CCM := $(if $(filter stm32f407,$(BOARD)),-DFF_IN_CCM=1)
# make flash (stm32f407 only)
PYOCD_TARGET := stm32f407vg
OPENOCD_CFG := -f interface/stlink.cfg -f target/stm32f4x.cfg

ifneq ($(V),1)
  Q := @
endif

CC := $(PREFIX)gcc
SIZE := $(PREFIX)size
OBJDUMP := $(PREFIX)objdump
BUILD ?= build/$(BOARD)$(if $(filter spi,$(FRONTEND)),-spi)
CTRL := ..

ARCH_FLAGS := -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard
WARN := -Wall -Wextra -Werror -Wshadow -Wconversion -Wno-sign-conversion
# DAC bits of the servo / co-processor images: 18 with the SPI front end (AD5781-class)
FE_DAC_BITS ?= $(if $(filter stm32f407-spi,$(BOARD)-$(FRONTEND)),18,12)
DEFS := -DPZ_RATE_HZ=$(RATE_HZ)u -DPZ_NUM_IRQ=$(NUM_IRQ) -DREC_WORDS=$(REC_WORDS)u -DFE_ADC_BITS=$(FE_BITS)u \
        -DFE_DAC_BITS=$(FE_DAC_BITS)u $(if $(PROFILE_H),-DPZ_HAVE_PROFILE=1) \
        $(if $(WATCHDOG_MS),-DPZ_WATCHDOG_MS=$(WATCHDOG_MS)u) \
        $(if $(UART_BAUD),-DPZ_UART_BAUD=$(UART_BAUD)u) -DILC_N_MAX=$(ILC_N_MAX)u -DFF_N_MAX=$(FF_N_MAX)u $(FF_CCM)
CFLAGS := -std=c11 $(WARN) $(OPT) -g -ffreestanding -fno-math-errno -ffunction-sections \
          -fdata-sections -fstack-usage $(ARCH_FLAGS) $(DEFS) -I$(CTRL)/include -I. -I$(BUILD)
LDFLAGS := $(ARCH_FLAGS) -nostartfiles -specs=nano.specs -specs=nosys.specs -T$(LDSCRIPT) \
           -L. -Wl,--gc-sections -Wl,--defsym=STACK_SIZE=$(STACK_SIZE) -Wl,--no-warn-rwx-segments
LDLIBS := -lc -lm -lgcc

CTRL_SRCS := $(CTRL)/src/pz_mrc.c $(CTRL)/src/pz_icsmc.c $(CTRL)/src/pz_observer.c \
             $(CTRL)/src/pz_frame.c $(CTRL)/src/pz_protocol.c $(CTRL)/src/pz_ilc.c \
             $(CTRL)/src/pz_filter.c
COMMON_SRCS := startup_cm4.c $(BOARD_SRC)
FW_SRCS := main.c link.c servo.c wave.c recorder.c $(FE_SRC)
ST_SRCS := selftest.c semihosting.c benchio.c
SB_SRCS := servobench.c servo.c wave.c recorder.c link.c semihosting.c benchio.c

obj = $(patsubst %.c,$(BUILD)/obj/%.o,$(subst ../,ctrl/,$(1)))
CTRL_OBJS := $(call obj,$(CTRL_SRCS))
COMMON_OBJS := $(call obj,$(COMMON_SRCS))
FW_OBJS := $(call obj,$(FW_SRCS))
ST_OBJS := $(call obj,$(ST_SRCS))
SB_OBJS := $(call obj,$(SB_SRCS))
PARAMS := $(BUILD)/params_gen.h
PROFILE ?= ../../config/board/first_power_on.toml
PROFILE_H := $(if $(filter spi,$(FRONTEND)),$(BUILD)/profile_gen.h)
HDRS := $(wildcard $(CTRL)/include/pz/*.h) $(wildcard $(CTRL)/src/*.h) $(wildcard *.h board/*.h)
FW_OBJS_DIRS := $(BUILD)/obj/board

FW_ELF := $(BUILD)/piezoctl_fw.elf
DAQ_ELF := $(BUILD)/piezoctl_daq.elf
DAQB_ELF := $(BUILD)/piezoctl_daqbench.elf
# The DAQ image: the firmware's sources + daq.c, compiled apart (its own DAC width and
# DAQ_FE_WAITS: the QEMU bridge waits for each DAC write), the front-end callbacks wrapped.
DAQ_FE_WAITS_mps2-an386 := 1
DAQ_FE_WAITS_stm32f407 := 0
DAQ_DAC_BITS ?= $(if $(filter stm32f407-spi,$(BOARD)-$(FRONTEND)),18,$(if $(filter mps2-an386,$(BOARD)),16,12))
DAQ_WAIT_MS ?= 10000
DAQ_DEFS := -DPZ_ROLE_DAQ=1 -DDAQ_FE_WAITS=$(DAQ_FE_WAITS_$(BOARD))u -DFE_DAC_BITS=$(DAQ_DAC_BITS)u \
            -DDAQ_WAIT_MS=$(DAQ_WAIT_MS)u
DAQ_SRCS := main.c daq.c link.c servo.c wave.c recorder.c $(FE_SRC)
DAQ_OBJS := $(patsubst %.c,$(BUILD)/daq/%.o,$(DAQ_SRCS) $(COMMON_SRCS))
DAQB_OBJS := $(patsubst %.c,$(BUILD)/daq/%.o,daqbench.c daq.c link.c semihosting.c benchio.c \
             $(COMMON_SRCS))
DAQ_WRAP := -Wl,--wrap=servo_fe_complete,--wrap=servo_fe_tick_missed
ST_ELF := $(BUILD)/piezoctl_selftest.elf
SB_ELF := $(BUILD)/piezoctl_servobench.elf

.PHONY: all size clean qemu qemu-servo qemu-selftest flash hil-qemu hil-servo hil-daq FORCE
all: $(FW_ELF) $(ST_ELF) $(SB_ELF) $(DAQ_ELF) $(DAQB_ELF) size

# Regenerated on every make (tools/gen_params.py rewrites it only when it changes), so a
# new RATE_HZ or an edited TOML always reaches the image.
$(PARAMS): FORCE
	@mkdir -p $(dir $@)
	$(Q)$(PYTHON) -m piezoctl.firmware_defaults --controller $(CONTROLLER) \
	    --observer $(OBSERVER) --rate-hz $(RATE_HZ) -o $(BUILD)/params.json
	$(Q)$(PYTHON) tools/gen_params.py --params $(BUILD)/params.json --rate-hz $(RATE_HZ) -o $@

# FRONTEND=spi: the first power-on profile, checked on every make (rewritten on change)
$(BUILD)/profile_gen.h: FORCE
	@mkdir -p $(dir $@)
	$(Q)$(PYTHON) tools/board_profile.py $(PROFILE) --header $@

# the control-rate code is compiled for speed (HOT_OPT comes after OPT, so it wins)
HOT_OBJS := $(addprefix $(BUILD)/obj/ctrl/src/,$(HOT_FILES)) $(addprefix $(BUILD)/obj/,$(FW_HOT_FILES))
$(HOT_OBJS): CFLAGS += $(HOT_OPT)

$(BUILD)/obj/ctrl/%.o: $(CTRL)/%.c $(HDRS)
	@mkdir -p $(dir $@)
	@printf "  CC      %s\n" $<
	$(Q)$(CC) $(CFLAGS) -I$(CTRL)/src -c $< -o $@
$(BUILD)/obj/%.o: %.c $(HDRS) $(PARAMS) $(PROFILE_H)
	@mkdir -p $(dir $@)
	@printf "  CC      %s\n" $<
	$(Q)$(CC) $(CFLAGS) -c $< -o $@

$(BUILD)/daq/%.o: %.c $(HDRS) $(PARAMS) $(PROFILE_H)
	@mkdir -p $(dir $@)
	@printf "  CC      %s (daq)\n" $<
	$(Q)$(CC) $(filter-out -DFE_DAC_BITS=%,$(CFLAGS)) $(DAQ_DEFS) -c $< -o $@
$(DAQ_ELF): $(DAQ_OBJS) $(CTRL_OBJS) $(LDSCRIPT) sections_cm4.ld
	@printf "  LD      %s\n" $@
	$(Q)$(CC) $(LDFLAGS) $(DAQ_WRAP) -Wl,-Map=$(@:.elf=.map) $(filter %.o,$^) $(LDLIBS) -o $@
$(DAQB_ELF): $(DAQB_OBJS) $(CTRL_OBJS) $(LDSCRIPT) sections_cm4.ld
	@printf "  LD      %s\n" $@
	$(Q)$(CC) $(LDFLAGS) -Wl,-Map=$(@:.elf=.map) $(filter %.o,$^) $(LDLIBS) -o $@

# the three images: startup and board, their own objects, the controller (one link rule)
$(FW_ELF): $(COMMON_OBJS) $(FW_OBJS) $(CTRL_OBJS)
$(ST_ELF): $(COMMON_OBJS) $(ST_OBJS) $(CTRL_OBJS)
$(SB_ELF): $(COMMON_OBJS) $(SB_OBJS) $(CTRL_OBJS)
$(FW_ELF) $(ST_ELF) $(SB_ELF): $(LDSCRIPT) sections_cm4.ld
	@printf "  LD      %s\n" $@
	$(Q)$(CC) $(LDFLAGS) -Wl,-Map=$(@:.elf=.map) $(filter %.o,$^) $(LDLIBS) -o $@

# flash = text + data (the .data initialisers live in flash); RAM = data + bss, where
# bss includes the STACK_SIZE reserved stack.
size: $(FW_ELF) $(ST_ELF) $(DAQ_ELF)
	@echo "Size report ($(BOARD), RATE_HZ=$(RATE_HZ), stack $(STACK_SIZE) B):"
	@$(SIZE) $(FW_ELF) $(ST_ELF) $(DAQ_ELF) | awk 'NR==1{printf "  %-44s %7s %7s\n","image","flash","RAM"} \
	    NR>1{printf "  %-44s %7d %7d\n",$$6,$$1+$$2,$$2+$$3}'
	@printf "  deepest stack frame (-fstack-usage, per function): "
	@cat $(BUILD)/obj/*.su $(BUILD)/obj/*/*.su $(BUILD)/obj/ctrl/src/*.su 2>/dev/null | \
	    sort -t'	' -k2 -n | tail -1

QEMU_BASE := $(QEMU) -M mps2-an386 -nographic -monitor none -icount shift=0
qemu-selftest: $(ST_ELF)
	timeout 60 $(QEMU_BASE) -semihosting-config enable=on,target=native -serial stdio \
	    -kernel $(ST_ELF)
qemu: $(FW_ELF)
	@echo "UART0 on tcp 127.0.0.1:$(QEMU_PORT) (QEMU waits for the connection)"
	$(QEMU_BASE) -serial tcp:127.0.0.1:$(QEMU_PORT),server=on,wait=on,nodelay=on \
	    -kernel $(FW_ELF)

# The servo with the emulated front end, for `piezoctl target` by hand: prints the port.
SERVO_EXPERIMENT ?= $(abspath ../../config/experiments/paper_step_disturbance.toml)
qemu-servo: $(FW_ELF)
	$(PYTHON) tools/qemu_servo.py $(FW_ELF) $(SERVO_EXPERIMENT) --port $(QEMU_PORT)

# The HIL test builds its own images (into a temporary BUILD) and boots QEMU itself;
# PIEZOCTL_REQUIRE_ARM=1 turns a missing toolchain into a failure instead of a skip.
hil-qemu:
	PIEZOCTL_REQUIRE_ARM=1 PIEZOCTL_HIL_DURATION=$(HIL_DURATION) PREFIX=$(PREFIX) QEMU=$(QEMU) \
	    $(PYTHON) -m pytest $(abspath ../../tests/firmware/test_hil_qemu.py) -q -s \
	    -p no:cacheprovider

# Fails loudly (exit 1) on a missed sample, a recorder gap, a log outside the derived bound
# or a run over HIL_SERVO_LIMIT seconds of wall time.
# Killing make (SIGTERM, Ctrl-C) ends the run, QEMU and the bridge (no QEMU left behind).
HIL_SERVO_LIMIT ?= 900
HIL_SERVO_OUT ?= $(abspath ../../runs/hil_servo)
# EXPERIMENT=NAME (a preset of config/experiments) or an absolute path; default the paper's
HIL_SERVO_EXPERIMENT ?= $(if $(EXPERIMENT),$(EXPERIMENT),$(abspath ../../config/experiments/paper_step_disturbance.toml))
# ARGS='...' (or HIL_SERVO_ARGS): more options of piezoctl.engines.hil_servo, e.g.
# ARGS='--set learning.table=/abs/DIR' (paths absolute: this runs in controller_c/firmware)
HIL_SERVO_ARGS ?= $(ARGS)
hil-servo:
	PREFIX=$(PREFIX) QEMU=$(QEMU) $(PYTHON) -m piezoctl.engines.hil_servo $(HIL_SERVO_EXPERIMENT) \
	    --out $(HIL_SERVO_OUT) --time-limit $(HIL_SERVO_LIMIT) $(HIL_SERVO_ARGS)

# The host loop against the DAQ role: deterministic (the bridge is the sample clock and
# waits for each DAC code, the DAQ for each command): a repeat gives the same log.csv.
# Fails (exit 1) on a missed sample or over HIL_DAQ_LIMIT seconds of wall time.
HIL_DAQ_LIMIT ?= 1800
HIL_DAQ_OUT ?= $(abspath ../../runs/hil_daq)
HIL_DAQ_EXPERIMENT ?= $(abspath ../../config/experiments/paper_step_disturbance.toml)
hil-daq:
	PREFIX=$(PREFIX) QEMU=$(QEMU) $(PYTHON) tools/hil_daq.py $(HIL_DAQ_EXPERIMENT) \
	    --out $(HIL_DAQ_OUT) --time-limit $(HIL_DAQ_LIMIT)

flash: $(FW_ELF)
ifeq ($(BOARD),mps2-an386)
	$(error make flash needs BOARD=stm32f407; use `make qemu` for mps2-an386)
endif
ifeq ($(FLASHER),openocd)
	openocd $(OPENOCD_CFG) -c "program $(FW_ELF) verify reset exit"
else
	pyocd flash --target $(PYOCD_TARGET) $(FW_ELF)
endif

clean:
	rm -rf build
