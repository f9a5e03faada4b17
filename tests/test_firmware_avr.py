"""The reference firmware on the ATmega328P and a Cortex-M4 (firmware/Makefile, cartpole_lab.rig.avr):
the cross builds and their sizes, the bad-input rules, and the firmware in simavr against the protocol
(the watchdog, the STOP latch, a corrupted frame, the e-stop)."""

from __future__ import annotations

import math
import os
import selectors
import shutil
import subprocess
import time
import tty
from pathlib import Path

import pytest

from cartpole_lab.cli import main
from cartpole_lab.rig import FrameDecoder, decode_info, decode_status, encode, firmware_dir
from cartpole_lab.rig.avr import (
    DEFAULT_BAUD,
    FirmwareError,
    SimulatedUno,
    build_firmware,
    check_baud,
    firmware_sizes,
    missing_tools,
    uart_setting,
)
from cartpole_lab.rig.frame import COMMAND, HELLO, INFO, QUERY, RESET, STATE, STATUS, STOP

FIRMWARE = firmware_dir()
needs_make = pytest.mark.skipif(shutil.which("make") is None, reason="no make on PATH")
needs_avr = pytest.mark.skipif(
    bool(missing_tools("avr")), reason="the ATmega328P build needs avr-gcc (apt-get install gcc-avr avr-libc)"
)
needs_arm = pytest.mark.skipif(
    bool(missing_tools("arm")),
    reason="the Cortex-M4 build needs arm-none-eabi-gcc "
    "(apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi)",
)

needs_simavr_or_board = pytest.mark.skipif(
    bool(missing_tools("avr-sim") or missing_tools("sim")) and not os.environ.get("CARTPOLE_LAB_UNO_PORT"),
    reason="the simavr runner needs avr-gcc and simavr's headers "
    "(apt-get install gcc-avr avr-libc simavr libsimavr-dev libsimavrparts1 libelf-dev pkg-config)",
)

# ---- the baud rate -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "baud,ubrr,u2x,error",
    [
        (250000, 3, False, 0.0),  # the default: exact
        (500000, 1, False, 0.0),
        (1000000, 0, False, 0.0),
        (76800, 12, False, 0.0016),
        (57600, 34, True, -0.0079),  # U2X: 0.8% (normal speed would be 2.1%)
        (115200, 16, True, 0.0212),  # Arduino's usual rate: 2.1% off at 16 MHz
        (9600, 103, False, 0.0016),
    ],
)
def test_uart_setting_matches_the_datasheet_table(baud, ubrr, u2x, error):
    setting = uart_setting(baud)
    assert (setting.ubrr, setting.double_speed) == (ubrr, u2x)
    assert setting.error == pytest.approx(error, abs=1e-4)


def test_a_baud_rate_more_than_two_percent_off_is_refused_in_one_line():
    assert check_baud(DEFAULT_BAUD).error == 0
    for baud in (115200, 230400, 921600):
        with pytest.raises(FirmwareError) as info:
            check_baud(baud)
        message = str(info.value)
        assert "\n" not in message and "the limit is 2%" in message and str(baud) in message
    with pytest.raises(FirmwareError, match="positive whole number"):
        uart_setting(0)


def test_an_unknown_target_is_refused_naming_the_known_ones(tmp_path):
    with pytest.raises(FirmwareError) as info:
        build_firmware("uno", tmp_path)
    message = str(info.value)
    assert "\n" not in message and "'uno'" in message
    assert all(name in message for name in ("host", "avr", "avr-sim", "arm", "sim"))
    assert not any(tmp_path.iterdir())


def test_cli_refuses_a_bad_baud_rate_with_exit_2(capsys):
    assert main(["fake-rig", "--pty", "--simavr", "--baud", "115200"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "2.12% off; the limit is 2%" in err
    assert main(["fake-rig", "--pty", "--baud", "250000"]) == 2  # --baud without --simavr
    assert "needs --simavr" in capsys.readouterr().err


def _make(*args: str, build: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        ["make", "-s", "-C", str(FIRMWARE), f"BUILD={build}", *args], capture_output=True, text=True
    )


@needs_make
def test_make_refuses_an_unknown_target_and_a_bad_baud_in_one_line(tmp_path):
    proc = _make("uno", build=tmp_path)
    assert proc.returncode == 2
    (line,) = proc.stderr.strip().splitlines()
    assert "unknown target 'uno'" in line and "avr avr-sim arm sim size" in line
    proc = _make("avr-sim", "BAUD=115200", build=tmp_path)
    assert proc.returncode == 2
    (line,) = proc.stderr.strip().splitlines()
    assert "BAUD=115200" in line and "2.12% off; the limit is 2%" in line
    assert not (tmp_path / "avr").exists()


@pytest.mark.slow
@needs_avr
def test_the_c_build_refuses_a_bad_baud_too(tmp_path):
    """A build that bypasses the Makefile meets the same 2% rule in the preprocessor."""
    base = ["avr-gcc", "-mmcu=atmega328p", "-std=c99", "-I", str(FIRMWARE / "core"), "-c"]
    source = str(FIRMWARE / "avr" / "rig_avr.c")
    bad = subprocess.run(
        [*base, "-DBAUD=115200UL", source, "-o", str(tmp_path / "a.o")], capture_output=True, text=True
    )
    assert bad.returncode != 0 and "within 2% (the limit)" in bad.stderr
    good = subprocess.run(
        [*base, "-DBAUD=57600UL", source, "-o", str(tmp_path / "b.o")], capture_output=True, text=True
    )
    assert good.returncode == 0, good.stderr


# ---- the cross builds and their sizes --------------------------------------------------------------


@pytest.fixture(scope="module")
def cross_build(tmp_path_factory):
    if missing_tools("avr") or missing_tools("arm"):
        pytest.skip("the cross builds need avr-gcc and arm-none-eabi-gcc")
    return build_firmware(["avr", "avr-sim", "arm"], tmp_path_factory.mktemp("cross"))


@pytest.mark.slow
@needs_avr
@needs_arm
def test_cross_builds_fit_the_uno_and_the_budget(cross_build):
    sizes = {s.name: s for s in firmware_sizes(cross_build)}
    assert set(sizes) == {"avr/rig_uno.elf", "avr/rig_uno_sim.elf", "arm/cp_*.o (the core)"}
    for name in ("avr/rig_uno.elf", "avr/rig_uno_sim.elf"):
        size = sizes[name]
        assert 2000 < size.flash <= 12288, name  # the stated budget (the Uno: 32,256 B after optiboot)
        assert 200 < size.ram <= 768, name  # the stated budget (the Uno: 2,048 B)
    assert 1000 < sizes["arm/cp_*.o (the core)"].flash < 8192
    assert (cross_build / "avr" / "rig_uno.hex").read_text().startswith(":")
    proc = _make("size", build=cross_build)
    assert proc.returncode == 0, proc.stderr
    assert "within budget" in proc.stdout and "rig_uno_sim.elf" in proc.stdout


@pytest.mark.slow
@needs_avr
@needs_arm
def test_make_size_fails_over_budget_in_one_line(cross_build):
    proc = _make("size", "FLASH_BUDGET=4000", build=cross_build)
    assert proc.returncode == 2
    (line,) = proc.stderr.strip().splitlines()
    assert "needs" in line and "the budget is FLASH_BUDGET=4000" in line
    proc = _make("size", "RAM_BUDGET=100", build=cross_build)
    assert proc.returncode == 2 and "the budget is RAM_BUDGET=100" in proc.stderr


@pytest.mark.slow
@needs_arm
def test_arm_build_is_thumb_hard_float(cross_build):
    proc = subprocess.run(
        ["arm-none-eabi-readelf", "-A", str(cross_build / "arm" / "cp_model.o")],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0
    assert "Cortex-M4" in proc.stdout or "7E-M" in proc.stdout
    assert "Tag_ABI_VFP_args: VFP registers" in proc.stdout  # hard float: floats passed in VFP registers


# ---- the firmware in simavr ----------------------------------------------------------------------------


REAL_PORT = os.environ.get("CARTPOLE_LAB_UNO_PORT")
"""A real Uno running `make -C firmware flash` on this USB serial port: the protocol tests run against it
(those that need the simulator skip); unset, they run against simavr."""
REAL_BAUD = int(os.environ.get("CARTPOLE_LAB_UNO_BAUD", str(DEFAULT_BAUD)))


class Link:
    """The test's end of the Uno's serial line: send a frame, wait for the answer to a seq."""

    def __init__(self, path: str, baud: int | None = None) -> None:
        self.serial = None
        if baud is None:  # the simulated Uno's pty
            self.fd = os.open(path, os.O_RDWR | os.O_NOCTTY)
            tty.setraw(self.fd)
        else:  # a real board: pyserial sets the line speed (250000 is not a POSIX constant)
            import serial

            self.serial = serial.Serial(path, baud, timeout=0)
            self.fd = self.serial.fileno()
            time.sleep(2.5)  # opening the port resets an Uno: its bootloader waits before the firmware
            self.serial.reset_input_buffer()
        self.decoder = FrameDecoder()
        self.pending: list = []

    def send(self, data: bytes) -> None:
        os.write(self.fd, data)

    def frames(self, seconds: float) -> list:
        """Every frame that arrives within ``seconds``."""
        out, self.pending = self.pending, []
        sel = selectors.DefaultSelector()
        sel.register(self.fd, selectors.EVENT_READ)
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            if sel.select(left):
                out += self.decoder.feed(os.read(self.fd, 512))
        sel.close()
        return out

    def request(self, kind: int, values=(), seq: int = 0, timeout: float = 5.0):
        self.send(encode(kind, seq, values))
        sel = selectors.DefaultSelector()
        sel.register(self.fd, selectors.EVENT_READ)
        end = time.monotonic() + timeout
        try:
            while (left := end - time.monotonic()) > 0:
                for i, frame in enumerate(self.pending):
                    if frame.seq == seq and frame.type in (STATE, STATUS, INFO):
                        del self.pending[: i + 1]
                        return frame
                if sel.select(left):
                    self.pending += self.decoder.feed(os.read(self.fd, 512))
        finally:
            sel.close()
        raise AssertionError(f"no answer to frame type {kind} seq {seq} within {timeout} s")

    def first(self, kind: int, timeout: float = 20.0):
        """The first frame of ``kind`` to arrive (unasked frames: the watchdog's STATUS)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for frame in self.frames(0.05):
                if frame.type == kind:
                    return frame
        raise AssertionError(f"no frame of type {kind} within {timeout} s")

    def sim_sleep(self, seconds: float, timeout: float = 30.0) -> None:
        """Wait until the firmware's clock (simulated time) has run ``seconds``: on a loaded machine
        simavr may fall behind the wall clock (it never runs ahead of it)."""
        start = self.status(seq=990)["t"]
        end = time.monotonic() + timeout
        while self.status(seq=991)["t"] - start < seconds:
            assert time.monotonic() < end, "simulated time stalled"
            time.sleep(0.05)

    def status(self, seq: int = 999) -> dict:
        frame = self.request(QUERY, seq=seq)
        assert frame.type == STATUS
        return decode_status(frame.values)

    def close(self) -> None:
        if self.serial is not None:
            self.serial.close()
        else:
            os.close(self.fd)


HANGING = (-2.0, 0.0, math.pi, 0.0)
"""A start 2 m left of the centre with the pole hanging at rest: pushed at 1 N, the cart takes seconds of
simulated time to reach the +2.4 m limit switch, however long a loaded machine stalls the test."""


def momentum(status: dict) -> float:
    """Horizontal momentum of cart and pole, kg m/s (CartPole-v1's masses and half-length)."""
    cart, pole, half = 1.0, 0.1, 0.5
    return (cart + pole) * status["x_dot"] + pole * half * status["theta_dot"] * math.cos(status["theta"])


@pytest.fixture(scope="module")
def uno_build(tmp_path_factory):
    """The runner and the ELF, built once for this module (watchdog 0.5 s: a loaded machine may stall
    the test's process for a tenth of a second, which the firmware's default 100 ms would catch)."""
    if missing_tools("avr-sim") or missing_tools("sim"):
        pytest.skip("the simavr runner needs avr-gcc and simavr's headers")
    build = build_firmware(["avr-sim", "sim"], tmp_path_factory.mktemp("uno"), watchdog_s=0.5)
    return build / "cp_simavr", build / "avr" / "rig_uno_sim.elf"


@pytest.fixture
def uno(request):
    """``(simulator, link)``: the simulated Uno, or ``(None, link)`` on CARTPOLE_LAB_UNO_PORT."""
    if REAL_PORT:
        link = Link(REAL_PORT, REAL_BAUD)
        link.request(STOP, seq=60000)  # whatever a test before left running
        yield None, link
        link.request(STOP, seq=60001)
        link.close()
        return
    runner, elf = request.getfixturevalue("uno_build")
    with SimulatedUno(runner=runner, elf=elf) as sim:
        link = Link(sim.path)
        yield sim, link
        link.close()


def needs_simulator(sim) -> None:
    if sim is None:
        pytest.skip("needs the simulated Uno (its plant or its e-stop pin), not a real board")


@pytest.mark.slow
@needs_simavr_or_board
def test_simulated_uno_handshake_and_real_time(uno):
    sim, link = uno
    needs_simulator(sim)
    info = decode_info(link.request(HELLO, (2.0, 50.0), seq=1).values)
    assert info["version"] == 2 and info["rate_hz"] == 50 and info["watchdog_s"] == pytest.approx(0.5)
    assert info["track_limit_m"] == pytest.approx(2.4) and info["max_rate_hz"] == 500
    first = link.request(RESET, (0.0, 0.0, 0.05, 0.0), seq=2)
    assert first.type == STATE and first.values[1:] == pytest.approx((0.0, 0.0, 0.05, 0.0), abs=1e-6)
    began = time.monotonic()
    time.sleep(0.3)
    later = link.request(COMMAND, (0.0,), seq=3)
    waited = time.monotonic() - began
    assert later.type == STATE
    # the firmware's clock ran, never ahead of the wall clock (paced; on a loaded machine behind it),
    # and the pole fell meanwhile by the model's equations
    assert 0.0 < later.values[0] <= waited + 0.01
    assert later.values[3] > 0.05 and later.values[4] > 0.0
    link.sim_sleep(0.3)
    summary = sim.close()
    assert 0.3 < summary["simulated_s"] <= summary["wall_s"] + 0.01


@pytest.mark.slow
@needs_simavr_or_board
def test_watchdog_zeroes_the_force_when_the_host_goes_quiet(uno):
    sim, link = uno
    watchdog = decode_info(link.request(HELLO, (2.0, 50.0), seq=100).values)["watchdog_s"]
    link.request(RESET, HANGING, seq=1)
    for seq in range(2, 8):
        answer = link.request(COMMAND, (1.0,), seq=seq)
        assert answer.type == STATE
        time.sleep(0.02)
    before = link.status(seq=50)
    assert before["force_N"] == 1.0
    tripped = decode_status(link.first(STATUS).values)  # silence: after the watchdog, a STATUS
    assert tripped["mode"] == "fault" and "watchdog" in tripped["faults"] and tripped["force_N"] == 0.0
    assert tripped["watchdog_trips"] == before["watchdog_trips"] + 1  # counted since power-up
    assert watchdog - 0.01 < tripped["t"] - tripped["t_last_command"] < watchdog + 0.2
    if sim is not None:
        # no force since: the cart and pole's horizontal momentum stays put (a frictionless plant;
        # the 1 N for the same 0.5 s would have added 0.5 kg m/s)
        p1 = momentum(link.status(seq=51))
        link.sim_sleep(0.5)
        p2 = momentum(link.status(seq=52))
        assert p1 > 0.1 and abs(p2 - p1) < 0.1, (p1, p2)
    refused = link.request(COMMAND, (1.0,), seq=53)
    assert refused.type == STATUS and decode_status(refused.values)["force_N"] == 0.0
    assert link.request(RESET, (), seq=54).type == STATE  # a RESET clears it


@pytest.mark.slow
@needs_simavr_or_board
def test_stop_latches_until_reset(uno):
    _, link = uno
    link.request(RESET, HANGING, seq=1)
    assert link.request(COMMAND, (1.0,), seq=2).type == STATE
    applied = link.status(seq=20)["commands"]  # counted since power-up
    trips = link.status(seq=21)["watchdog_trips"]
    assert link.request(STOP, (), seq=3).type == STATE
    for seq in (4, 5, 6):
        refused = link.request(COMMAND, (1.0,), seq=seq)
        assert refused.type == STATUS
        status = decode_status(refused.values)
        assert status["mode"] == "stopped" and status["force_N"] == 0.0 and status["commands"] == applied
    link.sim_sleep(0.8)  # longer than the watchdog: a stopped rig stays stopped, not faulted
    status = link.status()
    assert status["mode"] == "stopped" and status["watchdog_trips"] == trips
    assert link.request(RESET, (), seq=7).type == STATE
    accepted = link.request(COMMAND, (2.0,), seq=8)
    assert accepted.type == STATE and link.status(seq=9)["force_N"] == 2.0


@pytest.mark.slow
@needs_simavr_or_board
def test_a_corrupted_frame_is_counted_and_never_acted_on(uno):
    _, link = uno
    link.request(RESET, HANGING, seq=1)
    assert link.request(COMMAND, (1.0,), seq=2).type == STATE
    before = link.status(seq=20)
    frame = bytearray(encode(COMMAND, 3, (10.0,)))
    frame[8] ^= 0x10  # a bit of the force flipped in transit: the CRC no longer matches
    link.send(bytes(frame))
    assert link.frames(0.1) == []  # no answer
    status = link.status(seq=4)
    assert status["crc_errors"] == before["crc_errors"] + 1
    assert status["force_N"] == 1.0 and status["commands"] == before["commands"]
    assert status["mode"] == "run"
    assert link.request(COMMAND, (-1.0,), seq=5).type == STATE  # the next good frame is taken
    assert link.status(seq=6)["force_N"] == -1.0


@pytest.mark.slow
@needs_simavr_or_board
def test_estop_pin_faults_and_refuses_reset_while_pressed(uno):
    sim, link = uno
    needs_simulator(sim)
    link.request(RESET, HANGING, seq=1)
    assert link.request(COMMAND, (1.0,), seq=2).type == STATE
    sim.press_estop()
    assert "e-stop" in decode_status(link.first(STATUS).values)["faults"]
    refused = link.request(RESET, (), seq=3)
    assert refused.type == STATUS and decode_status(refused.values)["force_N"] == 0.0
    sim.release_estop()
    link.sim_sleep(0.05)
    assert link.request(RESET, (), seq=4).type == STATE
