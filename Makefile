# piezoctl — top-level entry points.
#
#   make run      set up everything (venv, C extension) and run the paper's
#                 step + disturbance experiment on the built-in emulator
#   make test     set up everything and run the whole test suite
#
# Other targets:
#   make install          create $(VENV) and install the three packages (editable, with cffi build)
#   make controller-arm   compile controller_c for Cortex-M4F (-Werror) and print its size
#   make firmware         firmware ELF for QEMU mps2-an386 (BOARD=stm32f407 for the board)
#   make flash            flash the STM32F407 board (pyocd or openocd)
#   make hil-qemu         firmware in QEMU as the controller of the emulated plant (lockstep)
#   make hil-servo        the loop ON the target in QEMU, the emulator as its analog front end:
#                         runs/hil_servo/{log.csv,metrics.json,plot.png,compare.json};
#                         EXPERIMENT=NAME, ARGS='...' more options of python -m
#                         piezoctl.engines.hil_servo (e.g. ARGS='--set learning.table=$$PWD/DIR';
#                         it runs in controller_c/firmware: give paths absolute)
#   make hil-daq          the host C loop (piezoctl run) <-> the DAQ firmware in QEMU <-> the
#                         emulator's front-end bridge: runs/hil_daq/{log.csv,metrics.json,
#                         plot.png,compare.json} (deterministic; vs the in-process run)
#   make qemu-servo       the same servo in QEMU for `piezoctl target info/run --port
#                         socket://127.0.0.1:4321` by hand (prints the port; Ctrl-C ends it)
#   make bench            benchmarks (ratios against a baseline in the same run)
#   make lint             ruff over the Python sources
#   make fuzz             the fuzzers' long budget (FUZZ_RUNS per C build, FUZZ_PY_RUNS Python
#                         inputs; clang 14 + libFuzzer): prints inputs and defects
#   make clean
#
# Variables: PYTHON (interpreter for the venv, default python3), VENV (default .venv),
#            EXPERIMENT (for `make run`, `make hil-servo`), OUT (output directory for
#            `make run`), ARGS (more options for `make hil-servo`).
PYTHON ?= python3
VENV ?= .venv
EXPERIMENT ?= config/experiments/paper_step_disturbance.toml
OUT ?= runs/paper_step_disturbance
PY := $(VENV)/bin/python
PIP := $(PY) -m pip --disable-pip-version-check -q

# controller_c: code that runs on the target; host_py/csrc: host-only C (batch engine, real-time loop)
C_SOURCES := $(wildcard controller_c/src/*.c controller_c/src/*.h controller_c/include/pz/*.h \
             hil_emulator/csrc/* host_py/csrc/*.c host_py/csrc/*.h host_py/cdef/*.cdef)
STAMP := $(VENV)/.stamp-installed

BOARD ?= mps2-an386

.PHONY: all install run test controller-arm firmware flash hil-qemu hil-servo hil-daq qemu-servo \
        bench lint \
        clean fuzz
all: test

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PIP) install --upgrade pip

# Re-installs (and so rebuilds the cffi extensions) when the C or the packaging changes.
$(STAMP): $(PY) host_py/pyproject.toml host_py/setup.py host_py/build_cffi.py \
          hil_emulator/pyproject.toml hil_emulator/setup.py hil_emulator/build_cffi.py \
          core_py/pyproject.toml $(C_SOURCES)
	$(PIP) install -e ./core_py -e ./hil_emulator -e './host_py[dev]'
	@touch $@

install: $(STAMP)

run: $(STAMP)
	$(VENV)/bin/piezoctl sim $(EXPERIMENT) --out $(OUT)

test: $(STAMP) lint
	$(PY) -m pytest tests -q -n 2 --dist loadgroup

controller-arm:
	$(MAKE) -C controller_c arm

firmware:
	$(MAKE) -C controller_c/firmware BOARD=$(BOARD)

flash:
	$(MAKE) -C controller_c/firmware BOARD=stm32f407 flash

hil-qemu: $(STAMP)
	$(MAKE) -C controller_c/firmware hil-qemu PYTHON=$(abspath $(PY))

hil-servo: $(STAMP)
	$(MAKE) -C controller_c/firmware hil-servo PYTHON=$(abspath $(PY)) HIL_SERVO_ARGS='$(ARGS)'

hil-daq: $(STAMP)
	$(MAKE) -C controller_c/firmware hil-daq PYTHON=$(abspath $(PY))

qemu-servo: $(STAMP)
	$(MAKE) -C controller_c/firmware qemu-servo PYTHON=$(abspath $(PY))

bench: $(STAMP)
	$(PY) benchmarks/bench_controller.py
	$(PY) benchmarks/bench_transports.py
	$(PY) benchmarks/firmware_budget.py
	$(PY) benchmarks/bench_sim.py
	$(PY) benchmarks/bench_realtime.py
	$(PY) benchmarks/bench_emulator.py
	$(PY) benchmarks/bench_live.py

FUZZ_RUNS ?= 10000000
FUZZ_PY_RUNS ?= 10000000
fuzz: $(STAMP)
	$(PY) tests/fuzz/run_fuzz.py --runs $(FUZZ_RUNS) --py-runs $(FUZZ_PY_RUNS)

lint: $(STAMP)
	$(VENV)/bin/ruff check core_py host_py hil_emulator tests benchmarks tools

clean:
	$(MAKE) -C controller_c clean
	rm -rf runs host_py/build hil_emulator/build core_py/build
