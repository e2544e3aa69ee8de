# IWGP/2 bench in C.
#   make            build/iwip-bench (the Linux bench) and build/libiwip_plant.so (ctypes, tests)
#   make check      the same with AddressSanitizer + UndefinedBehaviorSanitizer under build/asan/,
#                   then run the C unit tests (test vectors, replay rules, parser edge cases, bounds)
#   make sizes      size(1) of the protocol core for this host (and Cortex-M if arm-none-eabi-gcc exists),
#                   and flash/RAM of the mps2 firmware image
#   make mps2       build/mps2/iwip-bench.elf: the bench as Cortex-M7 firmware for QEMU's mps2-an500
#                   (emulator build: options and the DRBG seed on the semihosting command line)
#   make mps2-board build/mps2-board/iwip-bench.elf: the same without semihosting (real-board template)
#   make mcu-check  the framing/DRBG unit tests (host), then boot the mps2 image in qemu-system-arm and
#                   exchange a few frames over its serial port (tests/mcu_smoke.py); part of `make check`
#   make clean
# Only the system C compiler and libc/libm. -ffp-contract=off and no -ffast-math: the simulated
# plant must round exactly like the Python core (bit-identical lockstep runs).

CC      ?= cc
OPT     ?= -O2
WARN    := -Wall -Wextra -Wpedantic -Wshadow -Wstrict-prototypes -Wmissing-prototypes
FP      := -ffp-contract=off -fno-fast-math -fexcess-precision=standard
CSTD    := -std=c99
CPPFLAGS += -Iinclude
CFLAGS  ?=
CFLAGS  += $(CSTD) $(OPT) $(WARN) $(FP)
PORT_CPPFLAGS := -D_DEFAULT_SOURCE
SAN     := -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer -g

CORE    := src/sha256.c src/wire.c src/bench.c src/modes.c
SIM     := src/plant.c
PORT    := port/linux/main.c port/linux/keyfile.c
HDRS    := $(wildcard include/iwip/*.h) $(wildcard port/linux/*.h) src/bench_int.h
UNIT    := tests/unit.c

B := build
A := build/asan

.PHONY: all check asan sizes clean mps2 mps2-board mcu-check
all: $(B)/iwip-bench $(B)/libiwip_plant.so

$(B) $(A):
	mkdir -p $@

$(B)/iwip-bench: $(CORE) $(SIM) $(PORT) $(HDRS) | $(B)
	$(CC) $(CPPFLAGS) $(PORT_CPPFLAGS) $(CFLAGS) -o $@ $(CORE) $(SIM) $(PORT) -lm

$(B)/libiwip_plant.so: $(SIM) tests/plant_ffi.c $(HDRS) | $(B)
	$(CC) $(CPPFLAGS) $(CFLAGS) -shared -fPIC -o $@ $(SIM) tests/plant_ffi.c -lm

asan: $(A)/iwip-bench $(A)/unit

$(A)/iwip-bench: $(CORE) $(SIM) $(PORT) $(HDRS) | $(A)
	$(CC) $(CPPFLAGS) $(PORT_CPPFLAGS) $(CFLAGS) $(SAN) -o $@ $(CORE) $(SIM) $(PORT) -lm

$(A)/unit: $(CORE) $(SIM) port/linux/keyfile.c $(UNIT) $(HDRS) | $(A)
	$(CC) $(CPPFLAGS) $(PORT_CPPFLAGS) $(CFLAGS) $(SAN) -Iport/linux -o $@ $(CORE) $(SIM) port/linux/keyfile.c $(UNIT) -lm

check: all asan mcu-check
	./$(A)/unit ../docs/gateway-protocol.md

# ---- the bench on a Cortex-M (port/mps2): gcc-arm-none-eabi + newlib, qemu-system-arm
ARM_MCU  ?= -mcpu=cortex-m7 -mthumb -mfpu=fpv5-d16 -mfloat-abi=hard
MCU_SRC  := $(CORE) src/frame.c src/drbg.c $(SIM)
MPS2_SRC := port/mps2/startup.c port/mps2/board.c port/mps2/main.c
MPS2_HDR := $(HDRS) port/mps2/board.h port/mps2/mps2.ld
MCU_FLAGS = $(CPPFLAGS) -Iport/mps2 $(CSTD) -O2 $(WARN) $(FP) $(ARM_MCU) -ffunction-sections -fdata-sections \
	-nostartfiles --specs=nano.specs -Wl,--gc-sections -Tport/mps2/mps2.ld
PYTHON   ?= python3
QEMU_ARM ?= qemu-system-arm

mps2: $(B)/mps2/iwip-bench.elf
mps2-board: $(B)/mps2-board/iwip-bench.elf

$(B)/mps2 $(B)/mps2-board:
	mkdir -p $@

$(B)/mps2/iwip-bench.elf: $(MCU_SRC) $(MPS2_SRC) $(MPS2_HDR) | $(B)/mps2
	$(ARM_CC) $(MCU_FLAGS) -DIWIP_MPS2_EMULATOR -Wl,-Map=$(B)/mps2/iwip-bench.map -o $@ $(MCU_SRC) $(MPS2_SRC) -lm

$(B)/mps2-board/iwip-bench.elf: $(MCU_SRC) $(MPS2_SRC) $(MPS2_HDR) | $(B)/mps2-board
	$(ARM_CC) $(MCU_FLAGS) -Wl,-Map=$(B)/mps2-board/iwip-bench.map -o $@ $(MCU_SRC) $(MPS2_SRC) -lm

$(A)/mcu_unit: src/frame.c src/drbg.c src/sha256.c tests/mcu_unit.c $(HDRS) | $(A)
	$(CC) $(CPPFLAGS) $(CFLAGS) $(SAN) -o $@ src/frame.c src/drbg.c src/sha256.c tests/mcu_unit.c

# without the cross compiler or QEMU the emulated run is skipped with a message (scripts/setup.sh
# installs both; tests/test_firmware_mcu.py fails under CI=true without them)
mcu-check: $(A)/mcu_unit
	./$(A)/mcu_unit
	@if command -v $(ARM_CC) >/dev/null 2>&1 && command -v $(QEMU_ARM) >/dev/null 2>&1; then \
	  $(MAKE) --no-print-directory $(B)/mps2/iwip-bench.elf $(B)/mps2-board/iwip-bench.elf && \
	  $(PYTHON) tests/mcu_smoke.py --qemu $(QEMU_ARM) --image $(B)/mps2/iwip-bench.elf; \
	else echo "mcu-check: no $(ARM_CC) or $(QEMU_ARM): the emulated run is skipped"; fi

# RAM/flash of the protocol core (sha256 + wire + bench; no plant, no port): object sizes, the core
# linked with stub HAL functions (tests/size_probe.c), sizeof(iwip_bench), and the deepest stack frame.
ARM_CC ?= arm-none-eabi-gcc
ARM_FLAGS ?= -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16
SIZE_SRC := src/sha256.c src/wire.c src/bench.c src/modes.c
sizes: | $(B)
	@echo "== host ($$($(CC) -dumpmachine)), -Os"
	@for f in sha256 wire bench modes; do $(CC) $(CPPFLAGS) $(CSTD) -Os $(FP) -ffunction-sections -fdata-sections \
	  -fstack-usage -c src/$$f.c -o $(B)/$$f.o || exit 1; done
	size $(B)/sha256.o $(B)/wire.o $(B)/bench.o $(B)/modes.o
	$(CC) $(CPPFLAGS) $(CSTD) -Os $(FP) -ffunction-sections -fdata-sections -Wl,--gc-sections \
	  -o $(B)/size_probe $(SIZE_SRC) tests/size_probe.c -lm
	size $(B)/size_probe
	@nm -S --size-sort $(B)/size_probe | grep -E ' sizeof_(bench|session)$$' | sed 's/sizeof_\(.*\)$$/sizeof(iwip_\1)/' | \
	  while read a n t s; do printf "%s = %d bytes\n" "$$s" "0x$$n"; done
	@cat $(B)/sha256.su $(B)/wire.su $(B)/bench.su $(B)/modes.su | sort -t'	' -k2 -n | tail -1 | sed 's/^/deepest stack frame: /'
	@if command -v $(ARM_CC) >/dev/null 2>&1; then \
	  echo "== $(ARM_CC) $(ARM_FLAGS), -Os"; \
	  for f in sha256 wire bench modes; do \
	    $(ARM_CC) $(CPPFLAGS) $(CSTD) -Os $(FP) $(ARM_FLAGS) -ffunction-sections -fdata-sections -fstack-usage \
	      -c src/$$f.c -o $(B)/$$f.m4.o || exit 1; \
	  done; \
	  arm-none-eabi-size $(B)/sha256.m4.o $(B)/wire.m4.o $(B)/bench.m4.o $(B)/modes.m4.o; \
	  $(ARM_CC) $(CPPFLAGS) $(CSTD) -Os $(FP) $(ARM_FLAGS) -ffunction-sections -fdata-sections -Wl,--gc-sections \
	    --specs=nano.specs --specs=nosys.specs -o $(B)/size_probe.m4.elf $(SIZE_SRC) tests/size_probe.c -lm || exit 1; \
	  arm-none-eabi-size $(B)/size_probe.m4.elf; \
	  arm-none-eabi-nm -S --size-sort $(B)/size_probe.m4.elf | grep -E ' sizeof_(bench|session)$$' | sed 's/sizeof_\(.*\)$$/sizeof(iwip_\1)/' | \
	    while read a n t s; do printf "%s = %d bytes\n" "$$s" "0x$$n"; done; \
	  cat $(B)/sha256.m4.su $(B)/wire.m4.su $(B)/bench.m4.su $(B)/modes.m4.su | sort -t'	' -k2 -n | tail -1 | sed 's/^/deepest stack frame: /'; \
	else echo "no $(ARM_CC): Cortex-M sizes skipped"; fi
	@if command -v $(ARM_CC) >/dev/null 2>&1; then \
	  $(MAKE) --no-print-directory $(B)/mps2/iwip-bench.elf >/dev/null || exit 1; \
	  echo "== firmware image build/mps2/iwip-bench.elf ($(ARM_MCU), -O2; core + framing + DRBG + simulated plant + port)"; \
	  arm-none-eabi-size -A $(B)/mps2/iwip-bench.elf | grep -E '^\.(vectors|text|ARM.exidx|data|bss|stack) '; \
	  arm-none-eabi-size -A $(B)/mps2/iwip-bench.elf | awk '/^\.(vectors|text|ARM.exidx|data) /{f+=$$2} /^\.(data|bss|stack) /{r+=$$2} \
	    END{printf "flash %d bytes, RAM %d bytes (incl. stack)\n", f, r}'; \
	  arm-none-eabi-nm -S -t d --size-sort $(B)/mps2/iwip-bench.elf | \
	    awk '$$4=="P"{print "  of which the port (3 simulated plants with their delay rings, DRBG, frame buffer): " $$2+0 " bytes"} \
	      $$4=="the_bench"{print "  of which the bench core (iwip_bench): " $$2+0 " bytes"} \
	      $$4=="arena"{print "  of which newlib'"'"'s Bigint arena (strtod, printf of doubles): " $$2+0 " bytes"}'; \
	fi

clean:
	rm -rf $(B)
