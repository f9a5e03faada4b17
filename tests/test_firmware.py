"""The reference firmware (firmware/): the C core against the Python frame and model, and its host
build on a pseudo-terminal against the protocol and against ``cartpole-lab loop --plant serial:``."""

from __future__ import annotations

import csv
import ctypes
import json
import os
import selectors
import signal
import subprocess
import sys
import time
import tty
from pathlib import Path

import numpy as np
import pytest

from cartpole_lab.cli import main
from cartpole_lab.export import find_compiler
from cartpole_lab.export.c_model import MODEL_FIELDS, model_c_sources
from cartpole_lab.model import CartPoleParams, step
from cartpole_lab.rig import FrameDecoder, build_host_rig, crc16_ccitt, decode_info, decode_status, encode
from cartpole_lab.rig.firmware import CORE_SOURCES, STRICT_CFLAGS, firmware_dir
from cartpole_lab.rig.frame import COMMAND, HELLO, INFO, QUERY, RESET, STATE, STATUS, STOP

ROOT = Path(__file__).resolve().parents[1]
CC = find_compiler()
needs_cc = pytest.mark.skipif(CC is None, reason="no system C compiler (cc/gcc/clang) on PATH")
needs_pty = pytest.mark.skipif(not hasattr(os, "openpty"), reason="pseudo-terminals need a POSIX system")


def test_committed_model_is_the_generated_one():
    for name, text in model_c_sources().items():
        assert (firmware_dir() / "core" / name).read_text() == text, (
            f"firmware/core/{name} is stale: python -m cartpole_lab.export.c_model firmware/core"
        )


@pytest.fixture(scope="module")
def core_library(tmp_path_factory):
    """The core and the model as one shared library (for ctypes)."""
    if CC is None:
        pytest.skip("no system C compiler (cc/gcc/clang) on PATH")
    out = tmp_path_factory.mktemp("core") / "libcore.so"
    sources = [str(firmware_dir() / s) for s in CORE_SOURCES]
    cmd = [CC, *STRICT_CFLAGS, "-fPIC", "-shared", *sources, "-o", str(out), "-lm"]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    return ctypes.CDLL(str(out))


@pytest.fixture(scope="module")
def rig_binary(tmp_path_factory):
    if CC is None:
        pytest.skip("no system C compiler (cc/gcc/clang) on PATH")
    return build_host_rig(tmp_path_factory.mktemp("rig"))


@pytest.mark.slow
@needs_cc
def test_core_compiles_as_strict_c99_one_file_at_a_time(tmp_path):
    for source in CORE_SOURCES:
        cmd = [CC, *STRICT_CFLAGS, "-c", str(firmware_dir() / source), "-o", str(tmp_path / "x.o")]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr


@pytest.mark.slow
def test_c_crc_and_encoder_match_python(core_library):
    lib = core_library
    lib.cp_crc16.restype = ctypes.c_uint16
    lib.cp_crc16.argtypes = [ctypes.c_char_p, ctypes.c_size_t]
    assert lib.cp_crc16(b"123456789", 9) == 0x29B1
    rng = np.random.default_rng(0)
    for n in (0, 1, 7, 64, 200):
        data = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
        assert lib.cp_crc16(data, n) == crc16_ccitt(data)
    lib.cp_frame_encode.restype = ctypes.c_size_t
    out = ctypes.create_string_buffer(72)
    values = (ctypes.c_float * 5)(0.02, 0.0, 0.0, 0.05, -0.1)
    size = lib.cp_frame_encode(STATE, 1, values, 5, out)
    expected = bytes.fromhex("aa55020100140ad7a33c0000000000000000cdcc4c3dcdccccbd2fbf")  # docs/hardware.md
    assert out.raw[:size] == expected == encode(STATE, 1, (0.02, 0.0, 0.0, 0.05, -0.1))


@pytest.mark.slow
def test_c_model_step_matches_the_python_model(core_library):
    class Params(ctypes.Structure):
        _fields_ = [(name, ctypes.c_float) for name in MODEL_FIELDS]

    lib = core_library
    lib.cp_model_step.argtypes = [ctypes.POINTER(Params), ctypes.c_float * 4, ctypes.c_float, ctypes.c_float]
    for params in (CartPoleParams(dt=0.001), CartPoleParams(dt=0.001, cart_friction=0.1, pole_friction=0.01)):
        p = Params(*(getattr(params, name) for name in MODEL_FIELDS))
        rng = np.random.default_rng(1)
        for _ in range(200):
            s = rng.uniform([-2, -2, -np.pi, -5], [2, 2, np.pi, 5]).astype(np.float32).astype(np.float64)
            f = float(np.float32(rng.uniform(-10, 10)))
            buf = (ctypes.c_float * 4)(*s)
            lib.cp_model_step(ctypes.byref(p), buf, f, params.dt)
            np.testing.assert_allclose(list(buf), step(s, f, params), rtol=2e-5, atol=2e-5)


# --- the host build on a pty ---------------------------------------------------------------------


def start_rig(binary, *args, env=None, wait: float = 30):
    """``rig_host ARGS``: (process, device path)."""
    proc = subprocess.Popen(
        [str(binary), *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
    )
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    if not sel.select(timeout=wait):
        proc.kill()
        pytest.fail(f"rig_host did not print its device path within {wait:g} s")
    path = proc.stdout.readline().strip()
    assert path.startswith("/dev/"), path
    return proc, path


def stop_rig(proc) -> str:
    proc.terminate()
    try:
        _, err = proc.communicate(timeout=10)
    except subprocess.TimeoutExpired:  # pragma: no cover - a hung rig
        proc.kill()
        _, err = proc.communicate()
    return err


class Host:
    """A bare host: frames in and out of the pty, the answer to each request by its seq."""

    def __init__(self, path: str) -> None:
        self.fd = os.open(path, os.O_RDWR | os.O_NOCTTY)
        tty.setraw(self.fd)
        self.decoder = FrameDecoder()
        self.seq = 0
        self.unasked: list = []

    def send(self, data: bytes) -> None:
        os.write(self.fd, data)

    def answer(self, seq: int, timeout: float = 5.0):
        sel = selectors.DefaultSelector()
        sel.register(self.fd, selectors.EVENT_READ)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if sel.select(timeout=0.05):
                for frame in self.decoder.feed(os.read(self.fd, 4096)):
                    if frame.seq == seq:
                        return frame
                    self.unasked.append(frame)
        raise AssertionError(f"no answer to seq {seq}")

    def request(self, frame_type: int, values=(), seq: int | None = None):
        if seq is None:
            self.seq += 1
            seq = self.seq
        self.send(encode(frame_type, seq, values))
        return self.answer(seq)

    def status(self) -> dict:
        frame = self.request(QUERY)
        assert frame.type == STATUS
        return decode_status(frame.values)

    def close(self) -> None:
        os.close(self.fd)


@pytest.fixture
def rig(rig_binary, request):
    """A fresh host build and a host on its pty (watchdog 1 s: a loaded machine may stall the
    test's process; ``@pytest.mark.parametrize("rig", [S], indirect=True)`` sets another)."""
    watchdog = getattr(request, "param", 1.0)
    proc, path = start_rig(rig_binary, "--watchdog", str(watchdog))
    host = Host(path)
    yield proc, host
    host.close()
    stop_rig(proc)


@pytest.mark.slow
@needs_pty
def test_handshake_reports_version_rate_and_limits(rig):
    _, host = rig
    info = host.request(HELLO, (2.0, 100.0))
    assert info.type == INFO
    assert decode_info(info.values) == pytest.approx(
        {
            "version": 2,
            "rate_hz": 100,
            "watchdog_s": 1.0,
            "force_limit_N": 10,
            "track_limit_m": 2.4,
            "max_rate_hz": 1000,
        }
    )
    assert decode_info(host.request(HELLO, (2.0, 5000.0)).values)["rate_hz"] == 100  # beyond its maximum
    status = host.status()
    assert status["mode"] == "idle" and status["faults"] == [] and status["force_N"] == 0
    refused = host.request(COMMAND, (3.0,))  # idle: no RESET yet
    assert refused.type == STATUS and decode_status(refused.values)["commands"] == 0


@pytest.mark.slow
@needs_pty
def test_reset_with_state_then_commands_act_in_real_time(rig):
    _, host = rig
    start = (0.0, 0.0, 0.0, 0.0)
    first = host.request(RESET, start, seq=0)
    assert first.type == STATE and first.values[1:] == pytest.approx(start, abs=1e-6)
    host.request(COMMAND, (5.0,))
    time.sleep(0.2)  # the force keeps acting while no command comes
    second = host.request(COMMAND, (5.0,))
    assert second.type == STATE
    t, x, x_dot = second.values[:3]
    assert 0.18 < t < 5.0 and x_dot == pytest.approx(5.0 / 1.1 * t, rel=0.3) and x > 0
    again = host.request(COMMAND, (-5.0,), seq=host.seq)  # a resend: answered, not applied
    assert again.values == second.values and host.status()["force_N"] == 5.0
    assert host.request(COMMAND, (50.0,)).type == STATE and host.status()["force_N"] == 10.0  # clipped


@pytest.mark.slow
@needs_pty
def test_stop_latches_until_reset(rig):
    _, host = rig
    host.request(RESET, seq=0)
    assert host.request(COMMAND, (4.0,)).type == STATE
    assert host.request(STOP).type == STATE  # acknowledged with the state, as in protocol version 1
    refused = host.request(COMMAND, (4.0,))
    assert refused.type == STATUS
    status = decode_status(refused.values)
    assert status["mode"] == "stopped" and status["force_N"] == 0 and status["commands"] == 1
    assert host.request(RESET, seq=0).type == STATE
    assert host.request(COMMAND, (4.0,)).type == STATE and host.status()["mode"] == "run"


@pytest.mark.slow
@needs_pty
def test_a_bad_crc_frame_is_counted_and_never_acted_on(rig):
    _, host = rig
    host.request(RESET, seq=0)
    good = encode(COMMAND, 1, (6.0,))
    bad = good[:-1] + bytes([good[-1] ^ 0x01])
    host.send(bad)
    status = host.status()
    assert status["crc_errors"] == 1 and status["commands"] == 0 and status["force_N"] == 0
    host.send(encode(COMMAND, 1, (float("nan"),)))  # a good CRC around a non-finite force
    assert host.answer(1).type == STATUS
    status = host.status()
    assert status["bad_frames"] == 1 and status["commands"] == 0 and status["force_N"] == 0
    assert host.request(COMMAND, (6.0,)).type == STATE and host.status()["force_N"] == 6.0


@pytest.mark.slow
@needs_pty
@pytest.mark.parametrize("rig", [0.3], indirect=True)
def test_watchdog_zeroes_the_force_when_commands_stop(rig):
    _, host = rig
    host.request(RESET, seq=0)
    host.request(COMMAND, (2.0,))
    time.sleep(0.6)  # twice the watchdog
    report = [f for f in [*host.unasked, host.answer(host.seq, timeout=1.0)] if f.type == STATUS]
    assert report, "entering the fault sends one STATUS unasked"
    status = host.status()
    assert status["mode"] == "fault" and status["faults"] == ["watchdog"] and status["force_N"] == 0
    tripped = decode_status(report[0].values)  # sent when it tripped: 0.3 s after the last command
    assert status["watchdog_trips"] == 1 and 0.3 <= tripped["t"] - tripped["t_last_command"] < 0.4
    assert host.request(COMMAND, (2.0,)).type == STATUS  # latched
    assert host.request(RESET, seq=0).type == STATE and host.status()["mode"] == "run"


@pytest.mark.slow
@needs_pty
def test_estop_and_limit_switch_fault_and_refuse_reset(rig):
    proc, host = rig
    host.request(RESET, seq=0)
    host.request(COMMAND, (3.0,))
    proc.send_signal(signal.SIGUSR1)  # press the e-stop
    time.sleep(0.1)
    status = host.status()
    assert status["mode"] == "fault" and status["faults"] == ["e-stop"] and status["force_N"] == 0
    refused = host.request(RESET, seq=0)
    assert refused.type == STATUS and decode_status(refused.values)["inputs"] == ["e-stop"]
    proc.send_signal(signal.SIGUSR2)  # release it
    time.sleep(0.1)
    assert host.request(RESET, (2.3, 2.0, 0.0, 0.0), seq=0).type == STATE
    for _ in range(10):  # keep the watchdog fed while the cart runs into the switch at +2.4 m
        time.sleep(0.03)
        host.request(COMMAND, (0.0,))
    status = host.status()
    assert status["mode"] == "fault" and "limit switch +x" in status["faults"]


# --- the host loop against the firmware ----------------------------------------------------------


GENEROUS_LINK = ("--timeout", "0.05", "--retries", "10")
"""Link flags for a loaded machine, where a process may wait 100 ms for a core."""


def loop_process(path: str, log: Path, seconds: float = 60):
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    argv = ["loop", "lqr", "--plant", f"serial:{path}", "--seconds", str(seconds), "--log", str(log)]
    return subprocess.Popen(
        # generous waits: what is under test is the rig, not the link's defaults (test_rig_serial.py)
        [sys.executable, "-m", "cartpole_lab.cli", *argv, "--max-overruns", "100000", *GENEROUS_LINK],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=ROOT,
        # Ctrl-C as a terminal delivers it: a shell's background job inherits SIGINT ignored, and
        # Python then installs no KeyboardInterrupt handler (as test_cli_signals.py does)
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )


def wait_for_rows(log: Path, rows: int, proc, timeout: float = 120) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        if log.exists():
            with open(log, newline="") as f:
                if sum(1 for _ in csv.reader(f)) > rows:
                    return
        time.sleep(0.1)
    raise AssertionError(f"the loop did not log {rows} rows in {timeout} s")


@pytest.mark.slow
@needs_pty
def test_loop_balances_the_firmware_plant(tmp_path, capsys):
    """``fake-rig --pty --firmware`` (built by the CLI) under ``loop lqr --plant serial:PTY``."""
    if CC is None:
        pytest.skip("no system C compiler (cc/gcc/clang) on PATH")
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    env["XDG_CACHE_HOME"] = str(tmp_path / "cache")  # the build's cache: this test's own
    rig_cmd = [
        sys.executable,
        "-m",
        "cartpole_lab.cli",
        "fake-rig",
        "--pty",
        "--firmware",
        "--watchdog",
        "2",  # a loaded machine may stall the loop's process; the watchdog is tested elsewhere
    ]
    proc, path = start_rig(*rig_cmd, env=env, wait=120)
    try:
        rc = main(
            [
                "loop",
                "lqr",
                "--plant",
                f"serial:{path}",
                "--seconds",
                "5",
                "--json",
                "--max-overruns",
                "100000",
                *GENEROUS_LINK,
            ]
        )
        summary = json.loads(capsys.readouterr().out)
    finally:
        err = stop_rig(proc)
    assert rc == 0 and summary["fault"] is None, (summary["fault"], summary["link"])
    assert summary["steps"] == 250 and summary["return"] == 250
    assert abs(summary["final_obs"][2]) < 0.05 and abs(summary["final_obs"][0]) < 0.5
    assert "250 commands applied" in err and "mode 2" in err  # the run's end sent STOP


@pytest.mark.slow
@needs_pty
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM, signal.SIGINT], ids=["kill", "term", "int"])
def test_a_host_that_dies_leaves_no_force(rig_binary, tmp_path, sig):
    """SIGTERM and SIGINT: the host sends STOP; SIGKILL: it cannot, and the watchdog zeroes the force."""
    proc, path = start_rig(rig_binary, "--watchdog", "1")  # not shorter: a loaded machine stalls the loop
    log = tmp_path / "run.csv"
    loop = loop_process(path, log)
    try:
        wait_for_rows(log, 25, loop)
        loop.send_signal(sig)
        loop.communicate(timeout=30)
        time.sleep(1.5)
        host = Host(path)
        try:
            status = host.status()
        finally:
            host.close()
    finally:
        if loop.poll() is None:
            loop.kill()
        stop_rig(proc)
    assert status["force_N"] == 0 and status["commands"] >= 25
    if sig == signal.SIGKILL:
        assert status["mode"] == "fault" and status["faults"] == ["watchdog"]
    else:
        assert status["mode"] == "stopped" and status["faults"] == [], status


ARDUINO_STUB = """\
/* the parts of the Arduino core the sketch uses, declared only: a compile check on the host */
#include <stddef.h>
#include <stdint.h>
#define HIGH 1
#define LOW 0
#define OUTPUT 1
#define INPUT_PULLUP 2
#define RISING 3
#define A0 14
void pinMode(uint8_t pin, uint8_t mode);
int digitalRead(uint8_t pin);
void digitalWrite(uint8_t pin, uint8_t value);
void analogWrite(uint8_t pin, int value);
unsigned long micros(void);
void noInterrupts(void);
void interrupts(void);
int digitalPinToInterrupt(uint8_t pin);
void attachInterrupt(int interrupt, void (*handler)(void), int mode);
struct HardwareSerialStub {
    void begin(unsigned long baud);
    int available();
    int read();
    size_t write(const uint8_t *data, size_t n);
};
extern HardwareSerialStub Serial;
"""


@pytest.mark.slow
@pytest.mark.skipif(
    find_compiler() is None
    or not any(
        os.access(os.path.join(d, "g++"), os.X_OK) for d in os.environ.get("PATH", "").split(os.pathsep)
    ),
    reason="no C and C++ compiler (cc, g++) on PATH",
)
def test_arduino_sketch_compiles_against_the_core(tmp_path):
    """The sketch as the Arduino build sees it (the core in its src/), against declared Arduino calls."""
    import shutil

    sketch = tmp_path / "cartpole_rig"
    shutil.copytree(firmware_dir() / "arduino" / "cartpole_rig", sketch)
    shutil.copytree(firmware_dir() / "core", sketch / "src")
    (tmp_path / "stub").mkdir()
    (tmp_path / "stub" / "Arduino.h").write_text(ARDUINO_STUB)
    cmd = ["g++", "-std=c++11", "-Wall", "-Wextra", "-Werror", "-fsyntax-only", "-I", str(tmp_path / "stub")]
    proc = subprocess.run(
        [*cmd, "-x", "c++", str(sketch / "cartpole_rig.ino")], capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr


@pytest.mark.slow
@needs_pty
def test_the_host_refuses_a_rig_that_cannot_run_its_rate(rig_binary):
    from cartpole_lab.rig import PlantError, SerialPlant

    proc, path = start_rig(rig_binary, "--watchdog", "0.5")
    try:
        plant = SerialPlant(path, rate_hz=2000.0, timeout=0.5, retries=1)
        with pytest.raises(PlantError, match="runs at 50 Hz, not the loop's 2000 Hz"):
            plant.reset()
        plant.close()
        plant = SerialPlant(path, rate_hz=100.0, timeout=0.5, retries=1)
        assert plant.hello() == pytest.approx(
            {
                "version": 2,
                "rate_hz": 100,
                "watchdog_s": 0.5,
                "force_limit_N": 10,
                "track_limit_m": 2.4,
                "max_rate_hz": 1000,
            }
        )
        plant.close()
    finally:
        stop_rig(proc)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--firmware", "--drop-bytes", "0.1"], "no fault injection"),
        (["--firmware", "--param", "sensor_noise=0.1"], "the firmware's plant takes"),
        (["--firmware", "--param", "pole_mass=heavy"], "expected a number"),
        (["--watchdog", "-1"], "--watchdog"),
    ],
)
def test_fake_rig_user_errors(capsys, argv, message):
    assert main(["fake-rig", "--pty", *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1


@pytest.mark.slow
@pytest.mark.skipif(
    not any(
        os.access(os.path.join(d, "avr-gcc"), os.X_OK) for d in os.environ.get("PATH", "").split(os.pathsep)
    ),
    reason="no avr-gcc on PATH (Debian: apt-get install gcc-avr avr-libc)",
)
def test_core_builds_for_the_atmega328p(tmp_path):
    """The core is portable: strict C99 for the Uno's 8-bit chip, and a cp_rig fits its 2 KB of RAM."""
    flags = ["-mmcu=atmega328p", *STRICT_CFLAGS, "-Os"]
    for source in CORE_SOURCES:
        obj = tmp_path / (Path(source).stem + ".o")
        proc = subprocess.run(
            ["avr-gcc", *flags, "-c", str(firmware_dir() / source), "-o", str(obj)],
            capture_output=True,
            text=True,
        )
        assert proc.returncode == 0, proc.stderr
    probe = tmp_path / "size.c"
    probe.write_text('#include "cp_rig.h"\nchar rig_size[sizeof(cp_rig)];\n')
    obj = tmp_path / "size.o"
    subprocess.run(
        ["avr-gcc", *flags, "-I", str(firmware_dir() / "core"), "-c", str(probe), "-o", str(obj)], check=True
    )
    out = subprocess.run(["avr-nm", "-S", str(obj)], capture_output=True, text=True, check=True).stdout
    size = int(next(line.split()[1] for line in out.splitlines() if line.endswith("rig_size")), 16)
    assert size < 300  # of the Uno's 2048 bytes


@pytest.mark.slow
@needs_cc
def test_the_host_build_is_cached_per_source_version(tmp_path):
    from cartpole_lab.rig import cached_host_rig

    first = cached_host_rig(tmp_path)
    mtime = first.stat().st_mtime_ns
    assert cached_host_rig(tmp_path) == first and first.stat().st_mtime_ns == mtime  # built once
    assert [p.name for p in tmp_path.iterdir()] == [first.parent.name]  # no staging folder left
