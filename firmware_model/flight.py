"""The KayLion flight firmware on the ATmega328P: main loop, ISRs and peripherals over time.

What it models: the chapter's flight CPU (SEED_FACTS, section 11.3): a main loop at up to
200 Hz doing, in the chapter's order, (1) IMU receive (`vn100_rx`), (2) PPM (`ppm_decoder`),
(3) checks (`checks`), (4) control (the core engineer's `setpoints`, `pid`, `mixer`),
(5) PWM out (OCR writes to Timer0/Timer2, `timers`), (6) logging (`logger`), while the USART RX,
USART UDRE, Timer1 capture and (timer pacing) Timer1 compare ISRs preempt it (`interrupts`).

Time (DESIGN.md "Time"): firmware time is an integer count of CPU cycles; inputs and outputs
carry integer ns since power-on. An input event at t_ns is seen by the chip at the first cycle
at or after t_ns; an output at cycle c leaves at c * 1e9 // F_CPU ns (exact at 8 MHz).

How the CPU is advanced: the main program runs a script of work segments (cycles per task);
any ISR whose request falls inside a segment preempts it (one ISR at a time, lowest vector
first, one main instruction between ISRs), so a segment ends later by the ISR cycles it
suffered. Task logic is evaluated when its tick starts, from the inputs the chip has at that
moment (the RX ring, the last PPM frame); its hardware effects happen when its segment ends:
the OCR writes at the end of the "pwm" segment (effective at the next PWM BOTTOM), the log
record into the TX ring at the end of the "log" segment. A tick that runs long makes the next
one late, exactly as on the chip (`ticks` records start, lateness and cycles per task).

Pacing (setting `pacing`):
- "imu": the idle loop polls the RX ring and parses bytes as they come (those cycles hide in
  the gaps between bytes; only the backlog beyond the elapsed idle time delays anything); a tick
  starts when a good packet completes. With no packet for `imu_watchdog_periods` loop periods a
  tick runs anyway, so the checks can cut the motors on IMU loss.
- "timer": TIMER1_COMPA fires every loop period (OCR1A += period) and sets a flag; the tick
  parses whatever the ring holds. A flag set again before the loop took it is a missed tick.

Boot: the log header line is written with blocking Serial.print before the loop starts (the
CPU waits for TX ring room), then the loop runs.

The firmware has no battery sense: the mixer's mV commands become PWM compare counts through
the nominal battery voltage setting (`battery_nominal_mv`), in firmware_model/mixer.py only.
"""

from __future__ import annotations

from bisect import bisect_right
from collections import deque
from collections.abc import Callable, Iterable
from math import gcd
from typing import Final

from firmware_model.checks import FAILSAFE, FLAG_LATE, FLAG_LOG_DROPPED, FlightChecks
from firmware_model.cycles import CostTable, CycleMeter, default_costs
from firmware_model.errors import FirmwareModelError
from firmware_model.interrupts import VECTORS, InterruptController
from firmware_model.logger import FlightLogger
from firmware_model.mixer import MIX_DISARMED_OPS, MIX_OPS, MixerConfig, mix
from firmware_model.pid import PidAxis, PidLimits, gains_from_decimal
from firmware_model.ppm_decoder import PpmDecoder
from firmware_model.records import Record
from firmware_model.setpoints import SetpointConfig, StickMapper
from firmware_model.settings import FirmwareSettings
from firmware_model.timers import PwmOutputs, Timer1Capture
from firmware_model.usart import RX_FIFO_DEPTH, Usart0, usart_setting_for
from firmware_model.vn100_rx import ImuSample, Vn100AsciiReceiver, Vn100BinaryReceiver

__all__ = ["FlightFirmware", "FirmwareOutputs", "TickRecord", "TASKS", "FirmwareInputError"]

TASKS: Final[tuple[str, ...]] = ("imu", "ppm", "checks", "control", "pwm", "log")
# "never": far beyond any flight (2**60 cycles is millennia) and still a short int under
# mypyc, whose tagged ints box anything from 2**62 up and compare it through the slow path.
_INF: Final = 1 << 60
_U32: Final = 0xFFFFFFFF
_V_CAPT: Final = VECTORS["TIMER1_CAPT"]
_V_COMPA: Final = VECTORS["TIMER1_COMPA"]
_V_RX: Final = VECTORS["USART_RX"]
_V_UDRE: Final = VECTORS["USART_UDRE"]

# What happens when a main-program work segment ends (FlightFirmware._script).
_END_NOTHING: Final = 0
_END_START_TICK: Final = 1  # the IMU-paced tick's logic, with _next_tick_late / _sample
_END_WRITE_PWM: Final = 2
_END_COMMIT_LOG: Final = 3
_END_TICK: Final = 4
_END_BOOT_DONE: Final = 5

# Stick -> setpoint mapping per loop (setpoints.StickMapper.update), avr-gcc -Os shape
# [estimate]: 4 channels clamped and deadbanded (cmp16/branch), 3 Q16 multiplies, the yaw
# accumulator (add32, wrap cmp32) and the stores.
SETPOINT_OPS: Final[dict[str, int]] = {
    "ld_st_byte": 8 + 8, "cmp16": 4 * 4, "branch": 4 * 4 + 2, "add16": 4 * 2,
    "mul_s32_s32_s32": 4, "add32": 4 + 2, "cmp32": 2 + 3, "alu8": 12, "call_ret": 1,
}
# Writing four OCRs (STS each) from the mixer's compare values, plus the call.
PWM_OPS: Final[dict[str, int]] = {"ld_st_byte": 8, "call_ret": 1}
# TIMER1_COMPA (timer pacing): OCR1A += period (16-bit read-modify-write), set the tick flag.
COMPA_OPS: Final[dict[str, int]] = {"isr_entry_exit": 1, "ld_st_byte": 4 + 1, "add16": 1, "alu8": 1}
# Main-loop overhead per tick: the loop's own calls and the firmware clock read (TCNT1 and
# the software 32-bit extension).
LOOP_OPS: Final[dict[str, int]] = {"call_ret": 2, "ld_st_byte": 8, "add32": 1, "cmp16": 1, "branch": 2}


class FirmwareInputError(FirmwareModelError):
    """An input event the chip cannot have seen (time going backwards, bad byte or level)."""


def ns_to_cycle_ceil(t_ns: int, num: int, den: int) -> int:
    """ceil(t_ns * num / den): the first CPU cycle at or after `t_ns` (num/den = F_CPU / 1e9
    in lowest terms).

    Split as t_ns = q * den + r so that no product has a large operand: mypyc multiplies
    native ints in C only while both operands are non-negative and below 2**30, and takes a
    boxed slow path (hundreds of instructions) otherwise, which every ns time past 1.07 s is.
    """
    q = t_ns // den
    return q * num + ((t_ns - q * den) * num + den - 1) // den


class FirmwareOutputs(Record):
    """What left the chip in one run_until window.

    tx_times, tx_data: the UART TX bytes (to the OpenLog), each with the ns at which its stop
    bit ends, as two parallel sequences (the wire's bulk form: no object per byte); `tx` gives
    them as (t_ns, byte) pairs. pwm: (t_ns, channel, ocr) when a new compare value takes
    effect (channel 0..3 = motor 1..4, OC0A, OC0B, OC2A, OC2B); ticks: loop ticks that
    completed in the window.
    """

    _fields = ("tx_times", "tx_data", "pwm", "ticks")

    def __init__(self, tx_times: list[int], tx_data: bytes, pwm: list[tuple[int, int, int]],
                 ticks: int) -> None:
        self.tx_times = tx_times
        self.tx_data = tx_data
        self.pwm = pwm
        self.ticks = ticks

    @property
    def tx(self) -> list[tuple[int, int]]:
        """The TX bytes as (stop-bit end ns, byte), in time order."""
        return list(zip(self.tx_times, self.tx_data, strict=True))


class TickRecord(Record):
    """One loop tick: start/end cycles, lateness (cycles after its trigger), cycles per task,
    ISR cycles inside the tick window, and whether it had a new IMU packet."""

    _fields = ("start_cycle", "end_cycle", "late_cycles", "imu", "ppm", "checks", "control", "pwm",
               "log", "isr", "new_imu")

    def __init__(self, start_cycle: int, end_cycle: int, late_cycles: int, imu: int, ppm: int,
                 checks: int, control: int, pwm: int, log: int, isr: int, new_imu: bool) -> None:
        self.start_cycle = start_cycle
        self.end_cycle = end_cycle
        self.late_cycles = late_cycles
        self.imu = imu
        self.ppm = ppm
        self.checks = checks
        self.control = control
        self.pwm = pwm
        self.log = log
        self.isr = isr
        self.new_imu = new_imu

    @property
    def work_cycles(self) -> int:
        """Main-loop cycles of the tick (sum over TASKS)."""
        return self.imu + self.ppm + self.checks + self.control + self.pwm + self.log


class FlightFirmware:
    """The flight firmware model driven by timestamped wire events (see module docstring)."""

    def __init__(self, settings: FirmwareSettings | None = None, costs: CostTable | None = None):
        s = settings if settings is not None else FirmwareSettings.load()
        self.settings = s
        self.costs = costs if costs is not None else default_costs()
        self.meter = CycleMeter(self.costs)
        c = self.costs.cycles
        f = s.f_cpu_hz
        g = gcd(f, 1_000_000_000)
        self._ns_num, self._ns_den = f // g, 1_000_000_000 // g  # cycles = ns * num / den

        self.usart = Usart0(usart_setting_for(f, s.baud), s.rx_buffer_bytes, s.tx_buffer_bytes)
        self.timer1 = Timer1Capture(f, s.timer1_prescaler, s.ppm_capture_edge == "rising")
        self.pwm_timers = PwmOutputs(f, s.pwm_prescaler)
        self.interrupts = InterruptController()
        self.ppm = PpmDecoder(
            f_cpu_hz=f, timer1_prescaler=s.timer1_prescaler, channels=s.ppm_channels,
            sync_gap_us=s.ppm_sync_gap_us, min_pulse_us=s.ppm_min_pulse_us,
            max_pulse_us=s.ppm_max_pulse_us, loss_timeout_ms=s.ppm_loss_timeout_ms,
            costs=self.costs,
        )
        if s.imu_format == "binary":
            self.imu_rx: Vn100BinaryReceiver | Vn100AsciiReceiver = Vn100BinaryReceiver(
                s.imu_groups, s.imu_fields, self.costs)
        else:
            self.imu_rx = Vn100AsciiReceiver(self.costs)
        self.checks = FlightChecks(s, self.costs)
        self.logger = FlightLogger(s.log_layout, s.log_form, s.log_decimation, self.costs)
        self.mapper_config = SetpointConfig(
            max_angle_cdeg=s.max_angle_cdeg, deadband_us=s.deadband_us,
            max_yaw_rate_cdeg_s=s.max_yaw_rate_cdeg_s, loop_hz=s.loop_hz,
            throttle_max_mv=s.battery_nominal_mv,
        )
        self.mixer_config = MixerConfig(s.battery_nominal_mv)
        self._pid_gains = {
            axis: gains_from_decimal(*s.gains(axis), loop_hz=s.loop_hz,
                                     scale=s.output_scale(axis))
            for axis in ("roll", "pitch", "yaw")
        }
        self._chan_index = {name: i for i, name in enumerate(s.channel_map)}
        # What the tick reads on every loop, read once here as native ints: the settings are a
        # plain (non-compiled) dataclass and each attribute read of it is a generic lookup.
        self._thr_ch = self._chan_index["thr"]
        self._ail_ch = self._chan_index["ail"]
        self._ele_ch = self._chan_index["ele"]
        self._rud_ch = self._chan_index["rud"]
        self._timer1_prescaler = s.timer1_prescaler
        self._cycles_per_ms = s.f_cpu_hz // 1000
        self._failsafe_throttle_us = s.failsafe_throttle_us
        self._arm_throttle_low_us = s.arm_throttle_low_us
        self._log_always = s.log_when == "always"

        # cached kernel totals (cycles), from the cost table
        self._rx_isr = c("uart_rx_isr")
        self._udre_isr = c("uart_udre_isr")
        self._compa_isr = self.costs.total(COMPA_OPS)
        self._setpoint_cycles = self.costs.total(SETPOINT_OPS)
        self._mix_cycles = self.costs.total(MIX_OPS)
        self._mix_disarmed_cycles = self.costs.total(MIX_DISARMED_OPS)
        self._pwm_cycles = self.costs.total(PWM_OPS)
        self._loop_cycles = self.costs.total(LOOP_OPS)
        self.period_cycles = s.loop_period_cycles
        self._compa_period = s.timer1_ticks_per_loop * s.timer1_prescaler
        self._watchdog_cycles = s.imu_watchdog_periods * self.period_cycles
        self._log_start_cycle = s.log_start_delay_ms * (s.f_cpu_hz // 1000)
        self._log_tail_ticks = s.ms_to_timer1_ticks(s.log_tail_ms)
        self._log_check_cycles = self.logger.check_cycles
        self._log_record_cycles = self.logger.check_cycles + c("div_u32")  # + the t_ms divide
        self.reset()

    # ------------------------------------------------------------------------------ state

    def reset(self) -> None:
        """Power-on reset: every peripheral and task to its initial state, time 0."""
        self.usart.reset()
        self.timer1.reset()
        self.pwm_timers.reset()
        self.interrupts.reset()
        self.ppm.reset()
        self.imu_rx.reset()
        self.checks.reset()
        self.logger.reset()
        self.meter.reset()
        lim = self.settings
        self.pids = {
            axis: PidAxis(self._pid_gains[axis],
                          PidLimits(lim.pid_i_limit_mv, lim.pid_out_limit_mv, axis == "yaw"),
                          None)
            for axis in ("roll", "pitch", "yaw")
        }
        # the same three objects, for the tick (no dict lookup by axis name per loop)
        self._pid_roll = self.pids["roll"]
        self._pid_pitch = self.pids["pitch"]
        self._pid_yaw = self.pids["yaw"]
        self._pid_cycles = sum(p.step_cycles for p in self.pids.values())
        self.mapper = StickMapper(self.mapper_config)
        self.now = 0  # CPU cycle the model has reached
        self._input_floor = 0  # inputs before this cycle are in the simulated past
        self._rx_t: list[int] = []
        self._rx_b: list[int] = []  # a list: compiled, indexing it is a primitive (not so a bytearray's)
        self._rx_i = 0
        self._cap_t: list[int] = []
        self._cap_v: list[int] = []
        self._cap_i = 0
        self.capture_overwrites = 0
        self._compa_next = self._compa_period if self.settings.pacing == "timer" else _INF
        self._flag = False
        self._flag_cycle = 0
        self.missed_ticks = 0
        self._isr_end = 0
        # work segments [cycles, what happens when the segment ends (_END_*)]
        self._script: deque[list[int]] = deque()
        self._next_tick_late = 0  # the arguments of the pending _END_START_TICK
        self._next_tick_sample: ImuSample | None = None
        # the TX line: each byte's stop-bit end (ns) and the byte, drained by run_until (a
        # list, not a bytearray: compiled, list.append is a primitive, bytearray.append a
        # generic method call costing ~30x more)
        self._tx_t: list[int] = []
        self._tx_b: list[int] = []
        self._pwm_out: deque[tuple[int, int, int]] = deque()
        self._boot_pending = self.logger.header
        self.booted_cycle: int | None = None
        self._last_tick_start = 0
        self._idle_since = 0
        self._pending_imu_cycles = 0
        self.imu: ImuSample | None = None
        self.ticks: list[TickRecord] = []
        self._ticks_done = 0
        # the tick in progress, from _start_tick to _end_tick (fields of its TickRecord)
        self._in_tick = False
        self._cur_start = 0
        self._cur_late = 0
        self._cur_imu = 0
        self._cur_ppm = 0
        self._cur_checks = 0
        self._cur_control = 0
        self._cur_pwm = 0
        self._cur_log = 0
        self._cur_isr_at_start = 0
        self._cur_new_imu = False
        self._cur_compare = (0, 0, 0, 0)
        self._cur_record: bytes | None = None
        self._armed_prev = False
        self._disarmed_at: int | None = None
        self._armed_prev_log = False
        self._late_prev = False
        self.compare = (0, 0, 0, 0)
        self.u = (0, 0, 0)
        self.ticks_late = 0
        self.overruns = 0
        self.boot_cycles = 0

    # ------------------------------------------------------------------------------ inputs

    def _to_cycle(self, t_ns: int) -> int:
        """First cycle at or after t_ns."""
        return ns_to_cycle_ceil(t_ns, self._ns_num, self._ns_den)

    def _to_ns(self, cycle: int) -> int:
        return cycle * self._ns_den // self._ns_num

    def uart_rx(self, t_ns: int, byte: int) -> None:
        """A byte whose stop bit completes at t_ns on the RX line (from the VN-100)."""
        if not 0 <= byte <= 0xFF:
            raise FirmwareInputError(f"uart_rx: byte must be 0..255, got {byte!r}")
        cyc = self._to_cycle(t_ns)
        last = self._rx_t[-1] if len(self._rx_t) > self._rx_i else self._input_floor
        if cyc < last:
            raise FirmwareInputError(f"uart_rx: t_ns {t_ns} is before an earlier input or the "
                                     "simulated time")
        self._rx_t.append(cyc)
        self._rx_b.append(byte)

    def uart_rx_bytes(self, events: Iterable[tuple[int, int]]) -> None:
        """Many uart_rx events, in time order (`uart_rx_block` with the events as pairs)."""
        times: list[int] = []
        data: list[int] = []
        for t_ns, byte in events:
            if not 0 <= byte <= 0xFF:
                raise FirmwareInputError(f"uart_rx_bytes: byte must be 0..255, got {byte!r}")
            times.append(t_ns)
            data.append(byte)
        self.uart_rx_block(times, bytes(data))

    def uart_rx_block(self, times_ns: list[int], data: bytes) -> None:
        """`uart_rx_bytes` with the events as two parallel sequences: each byte of `data` and
        its stop-bit time (the RX wire's bulk form: no tuple per byte)."""
        if len(times_ns) != len(data):
            raise FirmwareInputError(f"uart_rx_block: {len(times_ns)} times for {len(data)} "
                                     "bytes")
        num, den = self._ns_num, self._ns_den
        last = self._rx_t[-1] if len(self._rx_t) > self._rx_i else self._input_floor
        if num == 1:  # F_CPU divides 1 GHz (8 MHz: 125 ns a cycle): one division per byte
            dm1 = den - 1
            cycles = [(t + dm1) // den for t in times_ns]
        else:
            cycles = [ns_to_cycle_ceil(t, num, den) for t in times_ns]
        for cyc in cycles:
            if cyc < last:
                raise FirmwareInputError("uart_rx_block: times must not decrease or be in the "
                                         "past")
            last = cyc
        self._rx_t.extend(cycles)
        self._rx_b.extend(data)

    def ppm_edge(self, t_ns: int, level: int) -> None:
        """The ICP1 pin (PPM from the receiver) takes `level` at t_ns."""
        if level not in (0, 1):
            raise FirmwareInputError(f"ppm_edge: level must be 0 or 1, got {level!r}")
        cyc = self._to_cycle(t_ns)
        last = self._cap_t[-1] if len(self._cap_t) > self._cap_i else self._input_floor
        if cyc < last:
            raise FirmwareInputError(f"ppm_edge: t_ns {t_ns} is in the past")
        icr = self.timer1.edge(cyc, level)
        if icr is not None:
            self._cap_t.append(cyc + (4 if self.timer1.noise_canceler else 0))
            self._cap_v.append(icr)

    # ------------------------------------------------------------------------------ ISRs

    def _earliest_request(self) -> int:
        r = self._rx_t[self._rx_i] if self._rx_i < len(self._rx_t) else _INF
        if self._cap_i < len(self._cap_t) and self._cap_t[self._cap_i] < r:
            r = self._cap_t[self._cap_i]
        u = self.usart.udre_request()
        if u is not None and u < r:
            r = u
        if self._compa_next < r:
            r = self._compa_next
        return r

    def _service_one(self) -> int:
        """Run the ISR the CPU takes next; returns its end cycle."""
        ic = self.interrupts
        reqs = []
        kinds = []
        if self._rx_i < len(self._rx_t):
            reqs.append((self._rx_t[self._rx_i], _V_RX))
            kinds.append(0)
        if self._cap_i < len(self._cap_t):
            reqs.append((self._cap_t[self._cap_i], _V_CAPT))
            kinds.append(1)
        u = self.usart.udre_request()
        if u is not None:
            reqs.append((u, _V_UDRE))
            kinds.append(2)
        if self._compa_next < _INF:
            reqs.append((self._compa_next, _V_COMPA))
            kinds.append(3)
        idx = ic.choose(reqs, ic.busy_until) if len(reqs) > 1 else 0
        req = reqs[idx][0]
        kind = kinds[idx]
        start = ic.next_start(req)
        if kind == 0:
            return self._rx_service(start)
        if kind == 1:
            i = self._cap_i
            # a second capture before the ISR read ICR1 overwrites the first
            while i + 1 < len(self._cap_t) and self._cap_t[i + 1] <= start:
                i += 1
                self.capture_overwrites += 1
            self._cap_i = i + 1
            cost = self.ppm.capture(self._cap_v[i])
            end = ic.service(self._cap_t[i], _V_CAPT, cost)
            self._trim_captures()
        elif kind == 2:
            end = ic.service(req, _V_UDRE, self._udre_isr)
            done, byte = self.usart.udre_isr(end)
            self._tx_t.append(done * self._ns_den // self._ns_num)
            self._tx_b.append(byte)
        else:
            end = ic.service(req, _V_COMPA, self._compa_isr)
            self._compa_next += self._compa_period
            if self._flag:
                self.missed_ticks += 1
            else:
                self._flag = True
                self._flag_cycle = end
        self._isr_end = end
        return end

    def _rx_service(self, start: int) -> int:
        i = self._rx_i
        rx_t = self._rx_t
        # bytes completing while the 2-byte FIFO is full are lost (DOR0)
        j = i + RX_FIFO_DEPTH
        if j < len(rx_t) and rx_t[j] <= start:
            k = j
            while k < len(rx_t) and rx_t[k] <= start:
                k += 1
            self.usart.rx_dor += k - j
            del rx_t[j:k]
            del self._rx_b[j:k]
        end = self.interrupts.service(rx_t[i], _V_RX, self._rx_isr)
        self.usart.rx_isr_put(self._rx_b[i], end)
        self._rx_i = i + 1
        if self._rx_i > 4096:
            del rx_t[:self._rx_i]
            del self._rx_b[:self._rx_i]
            self._rx_i = 0
        self._isr_end = end
        return end

    def _trim_captures(self) -> None:
        if self._cap_i > 1024:
            del self._cap_t[:self._cap_i]
            del self._cap_v[:self._cap_i]
            self._cap_i = 0

    def _service_until(
        self, stop: int, done: Callable[[], bool] | None = None, want: int | None = None
    ) -> bool:
        """Idle main loop: run ISRs that start before `stop`. True as soon as `done()` holds or
        the RX ring holds `want` bytes (self.now = the end of the ISR that made it so), else
        False with self.now = stop."""
        ic = self.interrupts
        ring = self.usart.rx_ring
        while True:
            if self._fast_rx_tx(stop, self._others_next(), want, done):
                return True
            r = self._earliest_request()
            start = r if r > ic.busy_until else ic.busy_until
            if start >= stop:
                if self.now < stop:
                    self.now = stop
                return False
            self.now = self._service_one()
            if want is not None and len(ring) >= want:
                return True
            if done is not None and done():
                return True

    def _fast_rx_tx(
        self, stop: int, others: int, want: int | None, done: Callable[[], bool] | None
    ) -> bool:
        """USART_RX and USART_UDRE ISRs, serialised exactly as `_service_one` would (RX wins
        ties: lower vector), in one tight loop until another source's request (`others`) or
        `stop`. True when `want` / `done()` is met."""
        ic = self.interrupts
        usart = self.usart
        rx_t = self._rx_t
        rx_b = self._rx_b
        i = self._rx_i
        n = len(rx_t)
        # The rings change only here while the loop runs, and are updated in bulk (before
        # done() looks at the USART, and at the end): the bytes put into the RX ring are
        # rx_b[run0:run0 + len(new_t)] (a full ring stays full until the main loop reads it,
        # so the bytes put are a prefix of those read; new_t holds their put cycles), and
        # the k bytes taken from the TX ring are its first k.
        ring = usart.rx_ring
        ring_times = usart.rx_ring_times
        ring_len = len(ring)
        run0 = i
        new_t: list[int] = []
        rx_cap = usart.rx_size - 1
        txr = usart.tx_ring
        txt = usart.tx_ring_times
        k = 0
        tx_n = len(txr)
        busy = ic.busy_until
        rx_cost = self._rx_isr
        ud_cost = self._udre_isr
        bc = usart.byte_cycles
        shift_end = usart.shift_end
        udr_empty = usart.udr_empty_at
        tx_t = self._tx_t
        tx_b = self._tx_b
        ns_num, ns_den = self._ns_num, self._ns_den
        rx_runs = rx_lat = rx_max = ud_runs = ud_lat = ud_max = 0
        put = drops = 0
        end = -1
        hit = False
        entry = 7  # response 4 + JMP 3
        want_n = want if want is not None else _INF
        while True:
            r_rx = rx_t[i] if i < n else _INF
            if k < tx_n:
                t0 = txt[k]
                r_ud = t0 if t0 > udr_empty else udr_empty
            else:
                r_ud = _INF
            r = r_rx if r_rx < r_ud else r_ud
            if r >= others:
                break
            start = r if r > busy else busy
            if start >= stop:
                break
            if r_rx <= start:
                j = i + RX_FIFO_DEPTH
                if j < n and rx_t[j] <= start:
                    m = j
                    while m < n and rx_t[m] <= start:
                        m += 1
                    usart.rx_dor += m - j
                    del rx_t[j:m]
                    del rx_b[j:m]
                    n = len(rx_t)
                end = start + rx_cost
                lat = start - r_rx + entry
                rx_runs += 1
                rx_lat += lat
                if lat > rx_max:
                    rx_max = lat
                if ring_len < rx_cap:
                    new_t.append(end)
                    ring_len += 1
                    put += 1
                else:
                    drops += 1
                i += 1
            else:
                end = start + ud_cost
                lat = start - r_ud + entry
                ud_runs += 1
                ud_lat += lat
                if lat > ud_max:
                    ud_max = lat
                k += 1
                s0 = end if end > shift_end else shift_end
                shift_end = s0 + bc
                udr_empty = s0
                tx_t.append(shift_end * ns_den // ns_num)
            busy = end + 1
            if ring_len >= want_n:
                hit = True
                break
            if done is not None:
                usart.shift_end = shift_end
                usart.udr_empty_at = udr_empty
                if new_t:
                    ring.extend(rx_b[run0:run0 + len(new_t)])
                    ring_times.extend(new_t)
                    new_t = []
                run0 = i
                if k:
                    tx_b.extend(txr[:k])
                    if k == len(txr):  # the usual case: a fresh list is cheaper than a del
                        txr = usart.tx_ring = []
                        txt = usart.tx_ring_times = []
                    else:
                        del txr[:k]
                        del txt[:k]
                    k = 0
                if done():
                    hit = True
                    break
                tx_n = len(txr)
        if new_t:
            ring.extend(rx_b[run0:run0 + len(new_t)])
            ring_times.extend(new_t)
        if k:
            tx_b.extend(txr[:k])
            if k == len(txr):
                usart.tx_ring = []
                usart.tx_ring_times = []
            else:
                del txr[:k]
                del txt[:k]
        if end >= 0:
            self.now = end
            self._isr_end = end
            ic.busy_until = busy
        usart.shift_end = shift_end
        usart.udr_empty_at = udr_empty
        usart.rx_bytes += put
        usart.rx_ring_drops += drops
        usart.tx_bytes += ud_runs
        if rx_runs:
            ic.account(_V_RX, rx_runs, rx_runs * rx_cost, rx_max, rx_lat)
        if ud_runs:
            ic.account(_V_UDRE, ud_runs, ud_runs * ud_cost, ud_max, ud_lat)
        if i > 4096:
            del rx_t[:i]
            del rx_b[:i]
            i = 0
        self._rx_i = i
        return hit

    def _others_next(self) -> int:
        """Earliest request of the sources other than USART RX/UDRE."""
        r = self._cap_t[self._cap_i] if self._cap_i < len(self._cap_t) else _INF
        return self._compa_next if self._compa_next < r else r

    def _work(self, w: int, limit: int) -> int:
        """Main program needs `w` cycles from self.now; ISRs preempt. Returns the cycles still
        left when `limit` is reached (0 when done; self.now = the finishing cycle)."""
        ic = self.interrupts
        t = self.now if self.now > self._isr_end else self._isr_end
        while True:
            r = self._earliest_request()
            nxt = r if r > ic.busy_until else ic.busy_until
            if nxt >= t + w:
                if t + w > limit:
                    if limit > t:
                        w -= limit - t
                        t = limit
                    self.now = t
                    return w
                self.now = t + w
                return 0
            if nxt >= limit:
                if limit > t:
                    w -= limit - t
                    t = limit
                self.now = t
                return w
            if nxt > t:
                w -= nxt - t
            t = self._service_one()

    # ------------------------------------------------------------------------------ main

    def run_until(self, t_ns: int) -> FirmwareOutputs:
        """Advance the CPU to t_ns; return the UART TX bytes, PWM updates and ticks of the window.

        Inputs up to t_ns must have been given first; later inputs may not precede t_ns.
        """
        limit = self._to_ns_cycle_floor(t_ns)
        if limit < self.now:
            limit = self.now
        ticks_before = self._ticks_done
        while True:
            if self._script:
                if not self._run_script(limit):
                    break
                continue
            if not self._idle_step(limit):
                break
        self._input_floor = limit
        # bytes are stamped in ns when shifted out, in order: those done by t_ns leave now
        tx_t = self._tx_t
        k = bisect_right(tx_t, t_ns)
        tx_times = tx_t[:k]
        tx_data = bytes(self._tx_b[:k])
        if k:
            del tx_t[:k]
            del self._tx_b[:k]
        num, den = self._ns_num, self._ns_den
        pwm = []
        pout = self._pwm_out
        while pout and pout[0][0] * den // num <= t_ns:
            c, ch, ocr = pout.popleft()
            pwm.append((c * den // num, ch, ocr))
        self.meter.task = "isr"
        isr_new = self.interrupts.isr_cycles - self.meter.task_cycles("isr")
        if isr_new > 0:
            self.meter.charge_cycles(isr_new)
        return FirmwareOutputs(tx_times, tx_data, pwm, self._ticks_done - ticks_before)

    def _to_ns_cycle_floor(self, t_ns: int) -> int:
        num, den = self._ns_num, self._ns_den
        q = t_ns // den
        return q * num + (t_ns - q * den) * num // den  # t_ns * num // den, small products

    def _run_script(self, limit: int) -> bool:
        script = self._script
        while script:
            seg = script[0]
            left = self._work(seg[0], limit)
            if left:
                seg[0] = left
                return False
            script.popleft()
            # a code, not a stored callable: a call through a stored bound method is a generic
            # call compiled, these are direct native calls
            what = seg[1]
            if what == _END_WRITE_PWM:
                self._write_pwm()
            elif what == _END_COMMIT_LOG:
                self._commit_log()
            elif what == _END_TICK:
                self._end_tick()
            elif what == _END_START_TICK:
                self._start_tick(self._next_tick_late, self._next_tick_sample, False)
                self._next_tick_sample = None
            elif what == _END_BOOT_DONE:
                self._boot_done()
        return True

    def _idle_step(self, limit: int) -> bool:
        """Idle main loop: decide the next script. False when `limit` is reached first."""
        if self._boot_pending:
            return self._boot_step(limit)
        if self.settings.pacing == "timer":
            if not self._flag:
                if not self._service_until(limit, lambda: self._flag):
                    return False
            self._flag = False
            late = self.now - self._flag_cycle
            self._start_tick(late if late > 0 else 0, None, timer=True)
            return True
        usart = self.usart
        rx = self.imu_rx
        deadline = self._last_tick_start + self._watchdog_cycles
        want = min(rx.needed(), usart.rx_capacity)
        if len(usart.rx_ring) < want:
            stop = deadline if deadline < limit else limit
            if not self._service_until(stop, want=want):
                if deadline <= limit and self.now >= deadline:
                    self._start_tick(0, None, timer=False)
                    return True
                return False
        data, times = usart.rx_take()
        cycles, samples, consumed = rx.feed(data, stop_after_packet=True)
        if consumed < len(data):
            usart.rx_unread(data[consumed:], times[consumed:])
        self._pending_imu_cycles += cycles
        last_put = times[consumed - 1] if consumed else self.now
        late = self.now - last_put if self.now > last_put else 0
        first_put = times[0] if times else self.now
        hidden = last_put - (first_put if first_put > self._idle_since else self._idle_since)
        if hidden < 0:  # bytes that waited in the ring through boot: none of the work hid
            hidden = 0
        visible = cycles - hidden if cycles - hidden > 0 else 0
        if samples:
            tail = rx.finalize_cycles if hasattr(rx, "finalize_cycles") else 0
            if visible < tail:
                visible = tail
            self._next_tick_late = late
            self._next_tick_sample = samples[-1]
            self._script.append([visible, _END_START_TICK])
        else:
            self._idle_since = self.now
            if visible:
                self._script.append([visible, _END_NOTHING])
        return True

    def _boot_step(self, limit: int) -> bool:
        usart = self.usart
        if self.now < self._log_start_cycle:  # setup() waits for the logger to come up
            return self._service_until(min(limit, self._log_start_cycle),
                                       lambda: False) or self.now < limit
        data = self._boot_pending
        n = usart.tx_enqueue(data, self.now)
        if n:
            self._boot_pending = data[n:]
            cost = n * self.logger.write_cycles
            self.boot_cycles += cost
            self.meter.task = "boot"
            self.meter.charge_cycles(cost)
            self._script.append([cost, _END_NOTHING])
            if not self._boot_pending:
                self._script.append([0, _END_BOOT_DONE])
            return True
        if not self._service_until(limit, lambda: usart.tx_free() > 0):
            return False
        return True

    def _boot_done(self) -> None:
        self.booted_cycle = self.now
        self._last_tick_start = self.now
        self._idle_since = self.now
        # bytes that piled up during boot are stale; the parser sees them as they are
        if self.settings.pacing == "timer":
            self._flag = False

    # ------------------------------------------------------------------------------ a tick

    def _start_tick(self, late: int, sample: ImuSample | None, timer: bool) -> None:
        """Run the six tasks' logic for a tick starting now (`late` cycles after its trigger)
        and queue their work segments."""
        start = self.now
        self._last_tick_start = start
        now_ticks = (start // self._timer1_prescaler) & _U32
        isr_at_start = self.interrupts.isr_cycles

        # (1) IMU
        if timer:
            data, _times = self.usart.rx_take()
            imu_cycles, samples, _ = self.imu_rx.feed(data)
            if samples:
                sample = samples[-1]
        else:
            imu_cycles = self._pending_imu_cycles
        self._pending_imu_cycles = 0
        imu_cycles += self._loop_cycles
        checks = self.checks
        if sample is not None:
            self.imu = sample
            checks.imu_packet(now_ticks)
        # (2) PPM
        ppm = self.ppm
        ppm_cycles = ppm.poll(now_ticks)
        ch = ppm.channels_us
        thr = ch[self._thr_ch]
        ail = ch[self._ail_ch]
        ele = ch[self._ele_ch]
        rud = ch[self._rud_ch]
        ppm_lost = ppm.lost
        # (3) checks
        checks_cycles = checks.update(now_ticks, ppm_lost, thr, rud)
        enabled = checks.motors_enabled
        # (4) control
        imu = self.imu
        if checks.state == FAILSAFE:
            thr, ail, ele, rud = self._failsafe_throttle_us, 1500, 1500, 1500
        # On arming, and while the throttle is still low (on the ground, where the integrators
        # would wind up against the floor and the arming rudder would turn the heading
        # setpoint), the PIDs restart and the heading setpoint follows the vehicle, as MultiWii
        # and most hobby firmware do.
        ground_idle = thr < self._arm_throttle_low_us
        pid_roll, pid_pitch, pid_yaw = self._pid_roll, self._pid_pitch, self._pid_yaw
        if enabled and (ground_idle or not self._armed_prev):
            pid_roll.reset()
            pid_pitch.reset()
            pid_yaw.reset()
            self.mapper.reset_heading(imu.yaw if imu is not None else 0)
        self._armed_prev = enabled
        sp_roll, sp_pitch, sp_yaw, sp_throttle = self.mapper.update_values(thr, ail, ele, rud)
        if imu is not None:
            u_roll = pid_roll.step(sp_roll, imu.roll, imu.p)
            u_pitch = pid_pitch.step(sp_pitch, imu.pitch, imu.q)
            u_yaw = pid_yaw.step(sp_yaw, imu.yaw, imu.r)
        else:
            u_roll = u_pitch = u_yaw = 0
        if not enabled:
            pid_roll.reset()
            pid_pitch.reset()
            pid_yaw.reset()
        out = mix(self.mixer_config, sp_throttle, u_roll, u_pitch, u_yaw, armed=enabled)
        compare = out.compare
        self.compare = compare
        self.u = (u_roll, u_pitch, u_yaw)
        control_cycles = (self._setpoint_cycles
                          + (self._mix_cycles if enabled else self._mix_disarmed_cycles)
                          + self._pid_cycles)
        # (5) PWM and (6) log
        pwm_cycles = self._pwm_cycles
        record = None
        if enabled:
            self._disarmed_at = None
        elif self._disarmed_at is None and self._armed_prev_log:
            self._disarmed_at = now_ticks
        self._armed_prev_log = enabled
        disarmed_at = self._disarmed_at
        log_now = self._log_always or enabled or (
            disarmed_at is not None and ((now_ticks - disarmed_at) & _U32) < self._log_tail_ticks)
        logger = self.logger
        if log_now and logger.due():
            flags = checks.flags(ppm_lost)
            if logger.dropped_since_last:
                flags |= FLAG_LOG_DROPPED
            if late:
                flags |= FLAG_LATE
            t_ms = (now_ticks * self._timer1_prescaler // self._cycles_per_ms) & _U32
            i = imu if imu is not None else ImuSample(0, 0, 0, 0, 0, 0, 0, 0, 0)
            values = (t_ms, i.roll, i.pitch, i.yaw, i.p, i.q, i.r, thr, ail, ele, rud,
                      u_roll, u_pitch, u_yaw, compare[0], compare[1], compare[2], compare[3],
                      flags)
            record, log_cycles = logger.format(values)
            log_cycles += self._log_record_cycles
        else:
            log_cycles = self._log_check_cycles
        self._in_tick = True
        self._cur_start = start
        self._cur_late = late
        self._cur_imu = imu_cycles
        self._cur_ppm = ppm_cycles
        self._cur_checks = checks_cycles
        self._cur_control = control_cycles
        self._cur_pwm = pwm_cycles
        self._cur_log = log_cycles
        self._cur_isr_at_start = isr_at_start
        self._cur_new_imu = sample is not None
        self._cur_compare = compare
        self._cur_record = record
        if late:
            self.ticks_late += 1
        self.meter.charge_each(TASKS, [imu_cycles, ppm_cycles, checks_cycles, control_cycles,
                                       pwm_cycles, log_cycles])
        # imu work of the imu-paced tick already ran in the idle loop; only the loop overhead
        # and the timer-paced parse take time here
        imu_time = imu_cycles if timer else self._loop_cycles
        script = self._script
        script.append([imu_time + ppm_cycles + checks_cycles + control_cycles, _END_NOTHING])
        script.append([pwm_cycles, _END_WRITE_PWM])  # this tick's _cur_compare
        script.append([log_cycles, _END_COMMIT_LOG])  # and _cur_record
        script.append([0, _END_TICK])

    def _write_pwm(self) -> None:
        """End of the tick's "pwm" segment: its four compare values go to the OCRs."""
        # the four channels written out (a loop over the tuple is generic iteration compiled)
        pwm = self.pwm_timers
        now = self.now
        out = self._pwm_out
        c0, c1, c2, c3 = self._cur_compare
        eff = pwm.write(0, c0, now)
        if eff is not None:
            out.append((eff, 0, c0))
        eff = pwm.write(1, c1, now)
        if eff is not None:
            out.append((eff, 1, c1))
        eff = pwm.write(2, c2, now)
        if eff is not None:
            out.append((eff, 2, c2))
        eff = pwm.write(3, c3, now)
        if eff is not None:
            out.append((eff, 3, c3))

    def _commit_log(self) -> None:
        """End of the tick's "log" segment: its record (if any) into the TX ring, or dropped."""
        record = self._cur_record
        if record is None:
            return
        lg = self.logger
        usart = self.usart
        n = len(record)
        if usart.tx_free() < n:
            lg.dropped += 1
            lg.dropped_since_last = True
            return
        usart.tx_enqueue(record, self.now)
        lg.records += 1
        lg.bytes_written += n
        lg.dropped_since_last = False

    def _end_tick(self) -> None:
        assert self._in_tick
        end = self.now
        start = self._cur_start
        isr = self.interrupts.isr_cycles - self._cur_isr_at_start
        self.ticks.append(TickRecord(start, end, self._cur_late, self._cur_imu, self._cur_ppm,
                                     self._cur_checks, self._cur_control, self._cur_pwm,
                                     self._cur_log, isr, self._cur_new_imu))
        if end - start > self.period_cycles:
            self.overruns += 1
        self._ticks_done += 1
        self._idle_since = end
        self._in_tick = False

    # ------------------------------------------------------------------------------ outputs

    def pin_edges(self, channel: int, t0_ns: int, t1_ns: int) -> list[tuple[int, int]]:
        """PWM pin levels of `channel` (0..3) over [t0_ns, t1_ns): (t_ns, level), the first
        entry the level at t0 (protocols.pwm style)."""
        a, b = self._to_cycle(t0_ns), self._to_cycle(t1_ns)
        return [(self._to_ns(c), lvl) for c, lvl in self.pwm_timers.edges(channel, a, b)]

    @property
    def time_ns(self) -> int:
        """The CPU's current time in ns."""
        return self._to_ns(self.now)

    def cycles_to_ns(self, cycles: int) -> int:
        """CPU cycles -> ns at this F_CPU (floor)."""
        return self._to_ns(cycles)
