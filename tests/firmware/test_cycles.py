"""Cost table loading and validation, and the cycle meter."""

import tomllib
from importlib import resources

import pytest

from firmware_model.cycles import (
    COST_KINDS,
    REQUIRED_OPS,
    CostTable,
    CycleMeter,
)
from firmware_model.errors import CostTableError
from firmware_model.mixer import MIX_DISARMED_OPS, MIX_OPS, Mixer, MixerConfig
from firmware_model.pid import (
    PID_STEP_OPS,
    PID_STEP_WRAP_OPS,
    PidAxis,
    PidLimits,
    gains_from_decimal,
)


def test_packaged_table_complete():
    t = CostTable.load()
    assert set(REQUIRED_OPS) <= set(t.ops())
    for op in t.ops():
        assert t.cycles(op) > 0
        assert t.source(op).strip()
        assert t.kind(op) in COST_KINDS


# The primitives tools/avr/calibrate.py measures on simavr (bench_prim.c), with the
# WIRE_FORMATS §4 BENCH net figure each one started from.
BENCH_FIGURES = {"mul_s16_s16_s32": 36, "mul_u16_u16_u32": 22, "mul_s32_s32_s32": 69,
                 "div_u16": 200, "div_u32": 600, "div_s32": 646, "float_to_s32": 104,
                 "s32_to_float": 56, "float_mul": 120, "float_add": 110, "isr_entry_exit": 30}


def test_contract_figures():
    t = CostTable.load()
    manual = {"ld_st_byte": 2, "alu8": 1, "add16": 2, "add32": 4, "cmp16": 2, "cmp32": 4,
              "shift16_bit": 2, "shift32_bit": 4, "branch": 2, "call_ret": 8, "mul8": 2}
    assert {k: t.cycles(k) for k in manual} == manual
    assert all(t.kind(k) == "manual" for k in manual)
    for op, bench in BENCH_FIGURES.items():
        # calibrated on simavr: the figure says where it came from, and a library routine
        # cannot land far from the BENCH figure of the same routine (min/max in the source)
        assert t.kind(op) == "measured", op
        assert "tools/avr/bench_prim.c" in t.source(op), op
        assert 0.6 * bench <= t.cycles(op) <= 1.4 * bench, (op, t.cycles(op))
    assert t.cycles("isr_entry_exit") == 30  # the disassembly count (WIRE_FORMATS §4)
    # the ISR estimates must include at least the bare entry/exit
    for op in ("uart_rx_isr", "uart_udre_isr", "icp1_isr"):
        assert t.cycles(op) > t.cycles("isr_entry_exit")


def _write(tmp_path, text):
    p = tmp_path / "costs.toml"
    p.write_text(text)
    return p


def _packaged_text():
    return resources.files("firmware_model").joinpath("costs.toml").read_text()


@pytest.mark.parametrize("row, reason", [
    ('cycles = 0\nsource = "x"\nkind = "manual"', "cycles"),
    ('cycles = "3"\nsource = "x"\nkind = "manual"', "cycles"),
    ('cycles = 3\nkind = "manual"', "source"),
    ('cycles = 3\nsource = ""\nkind = "manual"', "source"),
    ('cycles = 3\nsource = "x"\nkind = "guess"', "kind"),
    ('cycles = 3\nsource = "x"\nkind = "manual"\ncolour = 1', "unknown key"),
])
def test_malformed_entry_names_file_and_op(tmp_path, row, reason):
    p = _write(tmp_path, _packaged_text() + f"\n[ops.zz_bad_op]\n{row}\n")
    with pytest.raises(CostTableError) as exc:
        CostTable.load(p)
    msg = str(exc.value)
    assert "zz_bad_op" in msg and str(p) in msg and reason in msg


def test_missing_required_op_and_missing_file(tmp_path):
    data = tomllib.loads(_packaged_text())
    del data["ops"]["crc16_byte"]
    with pytest.raises(CostTableError, match="crc16_byte"):
        CostTable.from_mapping(data, origin="x.toml")
    with pytest.raises(CostTableError, match="nope.toml"):
        CostTable.load(tmp_path / "nope.toml")
    with pytest.raises(CostTableError, match="TOML"):
        CostTable.load(_write(tmp_path, "[ops\n"))
    with pytest.raises(CostTableError, match="unknown op"):
        CostTable.load().cycles("no_such_op")


def test_meter_charges_tasks_separately():
    m = CycleMeter()
    m.task = "imu"
    assert m.charge("uart_rx_isr", 3) == 3 * m.costs.cycles("uart_rx_isr")
    m.task = "pid"
    m.charge("mul_s16_s16_s32")
    m.charge_cycles(10)
    assert m.by_task == {"imu": 3 * m.costs.cycles("uart_rx_isr"),
                         "pid": m.costs.cycles("mul_s16_s16_s32") + 10}
    assert m.total == sum(m.by_task.values())
    m.reset()
    assert m.total == 0 and m.by_task == {}
    with pytest.raises(CostTableError):
        m.charge("mul8", -1)


def test_cached_kernel_totals_equal_per_op_sums():
    for ops in (PID_STEP_OPS, PID_STEP_WRAP_OPS, MIX_OPS, MIX_DISARMED_OPS):
        per_op = CycleMeter()
        for op, n in ops.items():
            per_op.charge(op, n)
        assert per_op.costs.total(ops) == per_op.total
    m = CycleMeter()
    axis = PidAxis(gains_from_decimal("1.60", "2.45", "0.51", loop_hz=200), PidLimits(500, 2000), m)
    axis.step(100, 0, 0)
    mixer = Mixer(MixerConfig(3700), m)
    mixer(1000, 10, 0, 0)
    ref = CycleMeter()
    for ops in (PID_STEP_OPS, MIX_OPS):
        for op, n in ops.items():
            ref.charge(op, n)
    assert m.total == ref.total
    # the path taken is what is charged: yaw's wrapped error, a disarmed mixer
    m.reset()
    yaw = PidAxis(gains_from_decimal("4.00", "0.75", "0.10", loop_hz=200),
                  PidLimits(500, 2000, wrap_angle=True), m)
    yaw.step(17000, -17000, 0)
    assert m.total == m.costs.total(PID_STEP_WRAP_OPS) == yaw.step_cycles
    m.reset()
    mixer(1000, 10, 0, 0, armed=False)
    assert m.total == m.costs.total(MIX_DISARMED_OPS) < mixer.mix_cycles


def test_kernel_ops_are_measured_with_their_provenance():
    t = CostTable.load()
    glue = set(_glue_ops())
    kernel_ops = [op for op in t.ops() if op.split("_")[0] in ("pid", "mix", "log", "vn", "ppm")
                  and op not in glue]
    assert len(kernel_ops) >= 40
    for op in kernel_ops:
        src = t.source(op)
        assert t.kind(op) == "measured", op
        assert "tools/avr/bench_" in src and "avr-gcc 5.4.0" in src and "simavr 1.6" in src, op
        assert "least squares" in src and "conformance vectors" in src, op
        assert "python3 -m tools.avr.calibrate --kernels --write" in src, op


def _glue_ops() -> list[str]:
    """The ops tools/avr/flight_calibrate.py measures: fw_* and the idle loop's vn_idle_*, but
    for the instants within a tick counted from the disassembly (its clock read, and the
    watchdog's re-arm after it), which are not costs."""
    t = CostTable.load()
    return [op for op in t.ops() if op.startswith(("fw_", "vn_idle_"))
            and op not in ("fw_clock_read", "fw_watchdog_arm")]


def test_the_firmwares_own_code_is_measured_on_the_flight_binary():
    """What the whole firmware adds around the kernels (tools/avr/flight_calibrate.py)."""
    t = CostTable.load()
    ops = _glue_ops()
    assert len(ops) >= 10
    for op in ops:
        src = t.source(op)
        assert t.kind(op) == "measured", op
        assert "the flight binary (tools/avr_firmware" in src and "simavr 1.6" in src, op
        assert "python -m tools.avr.flight_calibrate --write" in src, op


def test_time_conversion_by_the_clock_rule():
    from firmware_model.clock import ChipClock

    c = ChipClock(8_000_000)
    assert c.ns_at(1) == 125 and c.cycle_at(5_000_000) == 40_000
    assert c.ns_at(c.cycle_at(123_456_000)) == 123_456_000
    # off the 125 ns grid: seen at the next cycle; at 9.6 MHz a cycle's ns rounds up
    assert c.cycle_at(126) == 2 and c.cycle_at(125) == 1
    esc = ChipClock(9_600_000)
    assert esc.ns_at(1) == 105 and esc.cycle_at(105) == 2 and esc.cycle_at(104) == 1


def test_charge_each_is_a_task_and_a_charge_per_entry():
    tasks = ("imu", "ppm", "imu", "log")
    cycles = [5, 0, 7, 11]
    one, each = CycleMeter(), CycleMeter()
    one.task = each.task = "isr"
    one.charge_cycles(3)
    each.charge_cycles(3)
    for task, c in zip(tasks, cycles, strict=True):
        one.task = task
        one.charge_cycles(c)
    each.charge_each(tasks, cycles)
    assert list(each.by_task.items()) == list(one.by_task.items())  # same insertion order
    assert each.total == one.total and each.task == one.task == "log"
    with pytest.raises(CostTableError):
        each.charge_each(("imu",), [-1])
    with pytest.raises(CostTableError):
        each.charge_each(("imu", "ppm"), [1])
