"""Two servos with one ID on a bus where both answer. The emulator's twins each write
their own reply onto the pty after their own return delay (shared_id="interleave"):
at the same delay their bytes interleave (bad checksums, wrong lengths), a few bytes
apart they overlap, far apart the second comes whole after the first (extra bytes
after a valid reply). Every tool names "possible duplicate ID N"; one servo, even one
that loses a reply or answers late, never is."""
import pytest

from polypod import boards
from polypod.emulators import board_file
from polypod.emulators.dynamixel_emulator import DynamixelEmulator, ax12a, servos_for_board, xl430
from polypod.emulators.mpr121_model import MPR121Model, install
from polypod.hal.dynamixel_port import open_port
from polypod.hal.dynamixel_scan import answer, patient

LATENCY_MS = 12.0      # the emulator is a Python thread on a shared machine: replies can be late
TWIN = 33              # leg_yaw_3 of centipede8, an AX-12A
# return delays of the two (x 2 us): together, a few bytes apart, whole replies apart
TIMINGS = {"together": (250, 250), "overlapping": (0, 20), "apart": (0, 250)}
MODELS = {"ax12a": (ax12a, 1, 12), "xl430": (xl430, 2, 1060)}


def with_delays(servos, delays):
    for s, d in zip(servos, delays):
        s.table[s.t.RETURN_DELAY] = d
    return servos


@pytest.mark.slow
@pytest.mark.parametrize("timing", TIMINGS)
@pytest.mark.parametrize("model", MODELS)
def test_replies_that_overlap_are_a_possible_duplicate(model, timing):
    make, protocol, number = MODELS[model]
    twins = with_delays([make(TWIN), make(TWIN)], TIMINGS[timing])
    with DynamixelEmulator(twins, shared_id="interleave") as emu:
        port = open_port(emu.path, 1_000_000, LATENCY_MS)
        try:
            patient(port)
            found, duplicate = answer(port, TWIN, protocol, attempts=2)
        finally:
            port.close()
    assert duplicate
    if timing == "apart" and protocol == 2:
        # the first reply came whole, the second after it. (A 1.0 ping reads the model
        # number by a second transaction, which the twin's ping reply, 0.5 ms later, may
        # fall into or miss, by a fraction of a millisecond: its model may be lost.)
        assert found == number


@pytest.mark.parametrize("model", MODELS)
def test_one_servo_is_never_a_duplicate_though_it_loses_a_reply_or_answers_late(model):
    make, protocol, number = MODELS[model]
    alone = make(TWIN)
    with DynamixelEmulator([alone], shared_id="interleave") as emu:
        port = open_port(emu.path, 1_000_000, LATENCY_MS)
        try:
            patient(port)
            alone.drop_replies(1)
            assert answer(port, TWIN, protocol, attempts=3) == (number, False)
            assert answer(port, TWIN, protocol, attempts=3) == (number, False)
            alone.table[alone.t.RETURN_DELAY] = 254          # 508 us, past a 0.3 ms timeout: its reply comes
            port.set_timeout_ms(0.3)                          # after the ping gave up, into the next one
            assert not answer(port, TWIN, protocol, attempts=3)[1]
        finally:
            port.close()


@pytest.fixture
def bus_with_twins(tmp_path, monkeypatch, request):
    install(monkeypatch, {0x5A: MPR121Model(0x5A)})
    b8 = boards.load_board("centipede8")
    servos = servos_for_board(b8)
    first = next(s for s in servos if s.id == TWIN)
    with_delays([first, twin := ax12a(TWIN)], TIMINGS[request.param])
    with DynamixelEmulator([*servos, twin], shared_id="interleave") as emu:
        yield emu, board_file(tmp_path, emu.path, base="centipede8",
                              edit=lambda t: t.replace("latency_ms = 1.0", f"latency_ms = {LATENCY_MS}"))


@pytest.mark.slow
@pytest.mark.parametrize("bus_with_twins", ["together", "apart"], indirect=True)
@pytest.mark.parametrize("argv, said", [       # (scans: a 20 ms margin for an emulator on a busy machine)
    (["calibrate", "scan", "--port", "PORT", "--baud", "1000000", "--protocol", "1", "--max-id", "44",
      "--timeout-ms", "20"], ""),
    (["calibrate", "scan", "--board", "BOARD", "--baud", "1000000", "--max-id", "44", "--timeout-ms", "20"], ""),
    (["calibrate", "set-id", "--port", "PORT", "--from", str(TWIN), "--to", "99", "--yes"], ""),
    (["calibrate", "setup", "--board", "BOARD", "--yes"], "nothing written"),
    (["doctor", "--board", "BOARD"], "bus dxl: 15 of 16 servos answer at 1000000 bps"),
    (["run", "--hardware", "--board", "BOARD", "--cycles", "1", "--set", "loop.rate_hz=25"], "leg_yaw_3"),
], ids=["scan", "scan-board", "set-id", "setup", "doctor", "run"])
def test_every_tool_names_a_possible_duplicate_id(bus_with_twins, capsys, argv, said):
    from polypod.cli import main
    emu, path = bus_with_twins
    code = main([emu.path if a == "PORT" else str(path) if a == "BOARD" else a for a in argv])
    out = capsys.readouterr()
    text = out.out + out.err
    assert code != 0 and f"possible duplicate ID {TWIN}" in text and said in text, text
    assert emu.count("write") == 0 and emu.count("sync_write") == 0     # nothing renumbered, set up or moved
    assert sorted(s.id for s in emu.servos).count(TWIN) == 2 and not any(s.id == 99 for s in emu.servos)
