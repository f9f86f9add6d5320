"""The board kit's STM32F407 SPI + DMA front end (controller_c/firmware/board/
frontend_stm32f4_spi.c) on the host, its registers in memory (tests/firmware/c/
spi_harness.c plays the peripherals), against a transaction-level model of the parts
written from their data sheets:

* AD7606 (Analog Devices, Rev. C): 16-bit, simultaneous sampling, +-10 V range (RANGE
  high): LSB = 20 V / 2^16, two's complement output coding; conversion started by the
  CONVST rising edge (t2: CONVST high >= 25 ns), BUSY high for t_CONV <= 4.15 us (no
  oversampling), then the serial read: CS low, V1..V3 on DOUTA, 16 SCLKs each, the
  serial clock <= 23.5 MHz (VDRIVE > 4.75 V; we stay at 10.5 MHz for VDRIVE 3.3 V);
  200 kSPS per channel at most.
* AD5781 (Analog Devices, Rev. D): 18-bit; 24-bit write frames under SYNC low, R/W = bit
  23, register address bits 22..20 (001 DAC, 010 control), DAC code in bits 19..2;
  control register RBUF bit 1, OPGND bit 2, DACTRI bit 3, BIN/2sC bit 4, SDODIS bit 5
  (power-up: output clamped to ground, tristate, until written); SCLK <= 35 MHz; data
  taken on the SCLK falling edge (CPOL 0, CPHA 1); the output follows LDAC's falling edge.
* STM32F407 (RM0090 rev 19): SPI CR1 (CPHA 0, CPOL 1, MSTR 2, BR 5..3, SPE 6, SSI 8, SSM 9,
  DFF 11), DMA stream CR (EN 0, TCIE 4, DIR 7..6, MINC 10, PSIZE 12..11, MSIZE 14..13,
  CHSEL 27..25), the DMA request map (SPI1_RX DMA2 S0 C3, SPI1_TX DMA2 S3 C3, SPI2_TX
  DMA1 S4 C0), SPI1 on APB2 = 84 MHz, SPI2 on APB1 = 42 MHz, TIM2 at 84 MHz.

The test checks the framing (SPI modes, word sizes, DMA streams and channels, the DAC
frames), the conversion codes (SI values of the ADC codes, the DAC codes of volts) and the
timing budget of one period at the design's fastest rate (50 kHz, 20 us). No ARM tools.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
FW = ROOT / "controller_c" / "firmware"
CC = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")

pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler")

# ---- the transaction-level model (data sheets) -----------------------------------------
AD7606_RANGE_V = 10.0
AD7606_LSB_V = 2 * AD7606_RANGE_V / 2**16
AD7606_TCONV_MAX_S = 4.15e-6
AD7606_SCLK_MAX_HZ = 23.5e6
AD7606_CONVST_HIGH_MIN_S = 25e-9
AD7606_MAX_RATE_HZ = 200e3
AD5781_BITS = 18
AD5781_SCLK_MAX_HZ = 35e6
AD5781_LDAC_MIN_S = 20e-9
AMP_GAIN = 8.0        # HV amplifier: +-10 V DAC output -> +-80 V (docs/board.md)
APB2_HZ, APB1_HZ, TIM2_HZ = 84e6, 42e6, 84e6
# analog conditioning (docs/board.md): full scale -> +-10 V at the ADC input
FULL_SCALE = {"tip": 25.6e-6, "charge": 10.24e-6, "current": 102.4e-6}


def ad7606_code(volts: float) -> int:
    """Two's complement output code of an input voltage (+-10 V range), clipped."""
    return int(min(max(round(volts / AD7606_LSB_V), -32768), 32767))


def conditioned_volts(channel: str, value: float) -> float:
    """The ADC input of a physical value: full scale -> 10 V."""
    return value / FULL_SCALE[channel] * AD7606_RANGE_V


def ad5781_frame(register: int, data: int) -> list[int]:
    """A 24-bit write frame, MSB first (R/W = 0)."""
    w = (register & 0x7) << 20 | (data & 0xFFFFF)
    return [w >> 16 & 0xFF, w >> 8 & 0xFF, w & 0xFF]


def dac_code(volts: float) -> int:
    """The 18-bit offset-binary code the firmware sends for an amplifier output (frontend.h
    in float32: volts / LSB, LSB = 80 V / 2^17, rounded half away from zero, clipped)."""
    lsb = np.float32(80.0) / np.float32(2**17)
    c = np.float32(volts) / lsb
    mid = 2**17
    if c >= np.float32(2**18 - 1 - mid):
        return 2**18 - 1
    if c <= np.float32(-mid):
        return 0
    half = np.float32(0.5) if c >= 0 else np.float32(-0.5)
    return int(np.trunc(np.float32(c + half))) + mid


def spi_clock(cr1: int, pclk: float) -> float:
    return pclk / 2 ** (((cr1 >> 3) & 7) + 1)


@pytest.fixture(scope="module")
def harness(tmp_path_factory):
    exe = tmp_path_factory.mktemp("spi") / "spi_harness"
    subprocess.run(
        [CC, "-std=c11", "-O1", "-Wall", "-Wextra", "-Werror", "-DPZ_HOST_MOCK",
         "-DFE_ADC_BITS=16u", "-DFE_DAC_BITS=18u", f"-I{FW}", f"-I{FW / 'board'}",
         f"-I{ROOT / 'controller_c' / 'include'}",
         str(ROOT / "tests/firmware/c/spi_harness.c"),
         str(FW / "board/frontend_stm32f4_spi.c"), "-o", str(exe)],
        check=True, capture_output=True, text=True)

    def run(script: str) -> list[list[str]]:
        res = subprocess.run([str(exe)], input=script, capture_output=True, text=True,
                             check=True, timeout=30)
        return [ln.split() for ln in res.stdout.splitlines()]

    return run


def writes(lines, name):
    return [int(ln[2], 16) for ln in lines if ln[0] == "W" and ln[1] == name]


def test_start_configures_the_dac_then_zero_volts(harness) -> None:
    out = harness("start 50000\n" + "".join(f"reg {a}\n" for a in (
        0x4000002C, 0x40000034, 0x40000038, 0x40000018, 0x40013000, 0x40003800, 0x40013C00)))
    assert ["START", "0"] in out
    # two AD5781 frames under SYNC (PB12): control (output on, offset binary, RBUF, SDO off),
    # then the DAC register at mid-scale (0 V)
    ctrl = ad5781_frame(0b010, (1 << 1) | (1 << 4) | (1 << 5))
    mid = ad5781_frame(0b001, (2**17) << 2)
    assert writes(out, "SPI2_DR") == ctrl + mid
    sync = writes(out, "GPIOB_BSRR")
    assert sync[:1] == [1 << 12] and sync[1:] == [1 << 28, 1 << 12, 1 << 28, 1 << 12]
    reg = {int(ln[1], 16): int(ln[2], 16) for ln in out if ln[0] == "REG"}
    arr, ccr1, ccr2 = reg[0x4000002C], reg[0x40000034], reg[0x40000038]
    assert (arr + 1) / TIM2_HZ == pytest.approx(20e-6)  # 50 kHz
    assert ccr1 / TIM2_HZ >= AD7606_CONVST_HIGH_MIN_S and ccr1 < arr
    assert ccr2 / TIM2_HZ >= AD5781_LDAC_MIN_S and ccr1 < ccr2 < arr  # LDAC after CONVST
    ccmr1 = reg[0x40000018]
    assert (ccmr1 >> 4) & 7 == 6 and (ccmr1 >> 12) & 7 == 6  # PWM mode 1 on CH1, CH2
    spi1 = reg[0x40013000]
    assert spi1 & 0b11 == 0b11 and spi1 & (1 << 11) and spi1 & (1 << 2) and spi1 & (1 << 6)
    assert spi_clock(spi1, APB2_HZ) <= AD7606_SCLK_MAX_HZ
    spi2 = reg[0x40003800]
    assert spi2 & 0b11 == 0b01 and not spi2 & (1 << 11) and spi2 & (1 << 6)
    assert spi_clock(spi2, APB1_HZ) <= AD5781_SCLK_MAX_HZ
    assert reg[0x40013C00] & 1  # EXTI0 (BUSY) unmasked
    assert ["START", "-1"] in harness("start 100000\n")  # 10 us < the 11 us budget
    assert ["START", "0"] in harness("start 90000\n")


def test_sample_read_by_dma_and_conversion_codes(harness) -> None:
    values = [(5.0e-6, -2.0e-6, 1.0e-6), (-25.6e-6, 10.24e-6, 0.0),
              (12.3456e-6, 3.21e-6, -55.5e-6)]
    script = "start 50000\n"
    codes = []
    for tip, q, i in values:
        c = [ad7606_code(conditioned_volts(n, v))
             for n, v in zip(("tip", "charge", "current"), (tip, q, i), strict=True)]
        codes.append(c)
        script += f"sample {c[0]} {c[1]} {c[2]}\n"
    out = harness(script)
    rx = [ln for ln in out if ln[0] == "RX"]
    tx = [ln for ln in out if ln[0] == "TX"]
    for r, t in zip(rx, tx, strict=True):
        cr, ndtr, par = int(r[1], 16), int(r[2]), int(r[3], 16)
        assert cr & 1 and (cr >> 25) & 7 == 3 and (cr >> 6) & 3 == 0  # DMA2 S0 C3, P->M
        assert (cr >> 11) & 3 == 1 and (cr >> 13) & 3 == 1 and cr & (1 << 10)  # 16-bit, MINC
        assert cr & (1 << 4) and ndtr == 3 and par == 0x4001300C and r[4] == "buf"
        crt = int(t[1], 16)
        assert crt & 1 and (crt >> 25) & 7 == 3 and (crt >> 6) & 3 == 1  # DMA2 S3 C3, M->P
        assert not crt & (1 << 10) and int(t[2]) == 3 and int(t[3], 16) == 0x4001300C
    # CS (PA15): low before the read, high after it, once per sample
    assert writes(out, "GPIOA_BSRR")[1:] == [1 << 31, 1 << 15] * 3
    samples = [[float(v) for v in ln[1:]] for ln in out if ln[0] == "SAMPLE"]
    for s, c in zip(samples, codes, strict=True):
        want = [np.float32(np.float32(ci) * (np.float32(fs) / np.float32(32768)))
                for ci, fs in zip(c, FULL_SCALE.values(), strict=True)]
        assert s == pytest.approx([float(w) for w in want], rel=1e-7, abs=0)
    # -FS is code -32768 exactly; the codes resolve 16 bits of the full scale
    assert samples[1][0] == pytest.approx(-25.6e-6, rel=1e-7)
    assert abs(samples[2][0] - 12.3456e-6) <= FULL_SCALE["tip"] / 32768


def test_dac_write_frames_and_busy_drop(harness) -> None:
    volts = [0.0, 1.0, -1.0, 79.9, -80.0, 120.0, 0.0006103515625]
    script = "start 50000\n" + "".join(f"write {v}\n" for v in volts)
    out = harness(script)
    dma = [ln for ln in out if ln[0] == "DACDMA"]
    for v, d in zip(volts, dma, strict=True):
        cr, ndtr, par = int(d[1], 16), int(d[2]), int(d[3], 16)
        assert cr & 1 and (cr >> 25) & 7 == 0 and (cr >> 6) & 3 == 1 and cr & (1 << 10)
        assert (cr >> 11) & 3 == 0 and ndtr == 3 and par == 0x4000380C and d[4] == "frame"
        code = dac_code(v)
        assert [int(b, 16) for b in d[5:8]] == ad5781_frame(0b001, code << 2), v
        assert float(d[8]) == pytest.approx((code - 2**17) * 80.0 / 2**17, abs=1e-9)
    assert dac_code(120.0) == 2**18 - 1 and dac_code(-80.0) == 0
    # SYNC low per write, high after the DMA's completion interrupt
    assert writes(out, "GPIOB_BSRR")[5:] == [1 << 28, 1 << 12] * len(volts)
    # a write while the last one is on the wire is dropped and counted
    out = harness("start 50000\nwrite_pending 1.0\nwrite 2.0\ndropped\ncomplete_write\n"
                  "write 3.0\ndropped\n")
    assert [ln[1:] for ln in out if ln[0] == "DROPPED"] == [["1"], ["1"]]
    frames = [[int(b, 16) for b in ln[5:8]] for ln in out if ln[0] == "DACDMA"]
    assert frames[2] == ad5781_frame(0b001, dac_code(3.0) << 2)


def test_missed_conversion_feeds_the_watchdog(harness) -> None:
    # periods 1 and 2 end without a conversion (the update of 2 and of 3 see it), the
    # third completes (sample), the fourth update finds it done
    out = harness("start 50000\ntick\ntick\nsample 0 0 0\ntick\n")
    assert [ln[0] for ln in out if ln[0] in ("MISSED", "SAMPLE")] == ["MISSED", "MISSED",
                                                                        "SAMPLE"]


def test_timing_budget_of_a_period() -> None:
    """One 20 us period (50 kHz) of the board's DAQ: CONVST at 0, conversion (t_CONV max),
    the 48-bit read, the sample ISR (daqbench: 158 instructions at CPI 1.3, 168 MHz) and
    the host's command then written to the DAC (24 bits) before the next LDAC."""
    period = 20e-6
    read = 48 / spi_clock((1 << 0) | (1 << 1) | (2 << 3), APB2_HZ)
    isr = 158 * 1.3 / 168e6
    dac = 24 / spi_clock(0, APB1_HZ)
    ready = AD7606_TCONV_MAX_S + read + 1e-6 + isr  # 1 us: EXTI + DMA latency allowance
    assert read == pytest.approx(4.571e-6, rel=1e-3) and dac == pytest.approx(1.143e-6, rel=1e-3)
    assert ready < 0.55 * period  # the sample is with the host 11 us into the period
    assert ready + dac < period
    assert 1 / period <= AD7606_MAX_RATE_HZ
