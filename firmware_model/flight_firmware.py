"""The KayLion flight firmware: the program the ATmega328P runs, its main loop, ISR bodies and policy.

What it models: the chapter's flight CPU (SEED_FACTS, section 11.3): a main loop at up to
200 Hz doing, in the chapter's order, (1) IMU receive (`vn100_rx`), (2) PPM (`ppm_decoder`),
(3) checks (`checks`), (4) control (the core engineer's `setpoints`, `pid`, `mixer`),
(5) PWM out (OCR writes to Timer0/Timer2, `timers`), (6) logging (`logger`), while the USART RX,
USART UDRE, Timer1 capture and Timer1 compare ISRs preempt it (compare A paces the loop, or
compare B is the IMU pacing's watchdog). The chip it runs
on (clock, peripherals, interrupt arbitration, the main program's time, its pins) is
`firmware_model.atmega328p`; this module is what the firmware does on it.

A tick first reads the firmware clock (its stamp, `fw_clock_read` cycles in, later when an ISR
comes first). Tasks (2)-(6) are evaluated when its IMU task ends, from the inputs the chip has
at that moment (the last PPM frame); their hardware effects happen when their work segment ends: the OCR
writes at the end of the "pwm" segment (effective at the next PWM BOTTOM), the log record into
the TX ring at the end of the "log" segment. A tick that runs long makes the next one late,
exactly as on the chip (`ticks` records start, lateness and cycles per task).

Pacing (setting `pacing`):
- "imu": the idle loop polls the RX ring and parses bytes as they come (those cycles hide in
  the gaps between bytes; only the backlog beyond the elapsed idle time delays anything); a tick
  starts when a good packet completes. With no packet for `imu_watchdog_periods` loop periods a
  tick runs anyway, so the checks can cut the motors on IMU loss: Timer1 compare B's ISR marks
  the deadline, which each tick re-arms `fw_watchdog_arm` cycles after its clock read (until
  then an old deadline still fires it).
- "timer": TIMER1_COMPA fires every loop period (OCR1A += period) and sets a flag; the tick
  parses the ring until it finds it empty, the bytes that come during the parse included (a
  run of kl_vn_task), and its PPM poll follows that parse. A flag set again before the loop
  took it is a missed tick.

Boot: the log header line is written with blocking Serial.print before the loop starts (the
CPU waits for TX ring room), then the loop runs.

The firmware has no battery sense: the mixer's mV commands become PWM compare counts through
the nominal battery voltage setting (`battery_nominal_mv`), in firmware_model/mixer.py only.
"""

from __future__ import annotations

from typing import Final

from firmware_model.atmega328p import Atmega328p, FirmwareInputError, FirmwareOutputs
from firmware_model.checks import DISARMED, FAILSAFE, FLAG_LATE, FLAG_LOG_DROPPED, FlightChecks
from firmware_model.cycles import CostTable, default_costs
from firmware_model.interrupts import VECTORS, InterruptSource
from firmware_model.logger import FlightLogger
from firmware_model.mixer import MIX_DISARMED_OPS, MIX_OPS, MixerConfig, mix
from firmware_model.pid import PidAxis, PidLimits, gains_from_decimal
from firmware_model.ppm_decoder import PpmDecoder
from firmware_model.records import Record
from firmware_model.setpoints import SetpointConfig, StickMapper
from firmware_model.settings import FirmwareSettings
from firmware_model.vn100_rx import ImuSample, Vn100AsciiReceiver, Vn100BinaryReceiver

__all__ = ["FlightFirmware", "FirmwareOutputs", "TickRecord", "TASKS", "FirmwareInputError"]

TASKS: Final[tuple[str, ...]] = ("imu", "ppm", "checks", "control", "pwm", "log")
_U32: Final = 0xFFFFFFFF
_V_CAPT: Final = VECTORS["TIMER1_CAPT"]
_V_COMPA: Final = VECTORS["TIMER1_COMPA"]
_V_COMPB: Final = VECTORS["TIMER1_COMPB"]

# What happens when a main-program work segment ends (FlightFirmware._script).
_END_NOTHING: Final = 0
_END_START_TICK: Final = 1  # the IMU-paced tick's logic, with _next_tick_late / _sample
_END_WRITE_PWM: Final = 2
_END_COMMIT_LOG: Final = 3
_END_TICK: Final = 4
_END_BOOT_DONE: Final = 5
_END_CLOCK_READ: Final = 8  # the tick has read the firmware clock: its stamp, then its tasks
_END_TIMER_PARSE: Final = 6  # the timer-paced IMU task's parse so far has run: read on or go on
_END_TICK_BODY: Final = 7  # the timer-paced tick's tasks (2)-(6), after its IMU task

# The loop's own code around the kernels, as the flight binary spends it (tools/avr_firmware/
# flight_main.c on simavr; costs.toml fw_*, `python -m tools.avr.flight_conformance
# --calibrate`): a tick's entry (the clock read; with a new packet also its copy and the
# checks' timestamp), the PPM task's channel reads, the stick mapping with the control task's
# branches (and the heading reset's int32 modulo on the ticks that reset it), the four OCR
# writes, a log record's fields, flags and commit.
LOOP_OPS: Final[dict[str, int]] = {"fw_tick": 1}
LOOP_IMU_OPS: Final[dict[str, int]] = {"fw_tick_imu": 1}
PPM_TASK_OPS: Final[dict[str, int]] = {"fw_ppm_task": 1}
SETPOINT_OPS: Final[dict[str, int]] = {"fw_control": 1}
RESET_HEADING_OPS: Final[dict[str, int]] = {"fw_reset_heading": 1}
PWM_OPS: Final[dict[str, int]] = {"fw_pwm": 1}
LOG_RECORD_OPS: Final[dict[str, int]] = {"fw_log_record": 1, "div_u32": 1}  # + the t_ms divide
# The IMU-paced idle loop, per byte it parses as it comes (its poll's exit, the packet-
# complete test, the markers, the last empty read), and from a chunk's last byte arriving to
# what that byte sets off: waking from the poll.
IDLE_BYTE_OPS: Final[dict[str, int]] = {"vn_idle_byte": 1}
IDLE_WAKE_OPS: Final[dict[str, int]] = {"vn_idle_wake": 1}
# TIMER1_COMPA (timer pacing): OCR1A += period, then the tick flag set, or, found still set,
# a missed tick counted (python -m tools.avr.isr_costs measures both on the binary)
COMPA_OPS: Final[dict[str, int]] = {"timer1_compa_isr": 1}
COMPA_MISSED_OPS: Final[dict[str, int]] = {"timer1_compa_missed": 1}
# TIMER1_COMPB (IMU pacing): the IMU watchdog's compare sets watchdog_due
COMPB_OPS: Final[dict[str, int]] = {"timer1_compb_isr": 1}


class TickRecord(Record):
    """One loop tick: start/end cycles, lateness (cycles after its trigger), cycles per task,
    ISR cycles inside the tick window, whether it had a new IMU packet, and the RX bytes its
    IMU task parsed."""

    _fields = ("start_cycle", "end_cycle", "late_cycles", "imu", "ppm", "checks", "control", "pwm",
               "log", "isr", "new_imu", "imu_bytes")

    def __init__(self, start_cycle: int, end_cycle: int, late_cycles: int, imu: int, ppm: int,
                 checks: int, control: int, pwm: int, log: int, isr: int, new_imu: bool,
                 imu_bytes: int = 0) -> None:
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
        self.imu_bytes = imu_bytes

    @property
    def work_cycles(self) -> int:
        """Main-loop cycles of the tick (sum over TASKS)."""
        return self.imu + self.ppm + self.checks + self.control + self.pwm + self.log


class FlightFirmware(Atmega328p):
    """The ATmega328P running the flight firmware (module docstring); its pins are
    `Atmega328p`'s. `batch_isrs`: see firmware_model/atmega328p.py."""

    def __init__(self, settings: FirmwareSettings | None = None, costs: CostTable | None = None,
                 *, batch_isrs: bool = True) -> None:
        s = settings if settings is not None else FirmwareSettings.load()
        table = costs if costs is not None else default_costs()
        super().__init__(f_cpu_hz=s.f_cpu_hz, baud=s.baud, costs=table,
                         rx_buffer_bytes=s.rx_buffer_bytes, tx_buffer_bytes=s.tx_buffer_bytes,
                         timer1_prescaler=s.timer1_prescaler,
                         capture_rising=s.ppm_capture_edge == "rising",
                         pwm_prescaler=s.pwm_prescaler, batch_isrs=batch_isrs)
        self.settings = s
        f = s.f_cpu_hz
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
        # the axes whose command goes into the mixer reversed (settings roll_sign etc.)
        self._roll_reversed = s.roll_sign < 0
        self._pitch_reversed = s.pitch_sign < 0
        self._yaw_reversed = s.yaw_sign < 0

        # cached kernel totals (cycles), from the cost table
        self._compa_isr = self.costs.total(COMPA_OPS)
        self._compa_missed_isr = self.costs.total(COMPA_MISSED_OPS)
        self._compb_isr = self.costs.total(COMPB_OPS)
        self._setpoint_cycles = self.costs.total(SETPOINT_OPS)
        self._reset_heading_cycles = self.costs.total(RESET_HEADING_OPS)
        self._mix_cycles = self.costs.total(MIX_OPS)
        self._mix_disarmed_cycles = self.costs.total(MIX_DISARMED_OPS)
        self._pwm_cycles = self.costs.total(PWM_OPS)
        self._loop_cycles = self.costs.total(LOOP_OPS)
        self._loop_imu_cycles = self.costs.total(LOOP_IMU_OPS)
        self._ppm_task_cycles = self.costs.total(PPM_TASK_OPS)
        self._idle_byte_cycles = self.costs.total(IDLE_BYTE_OPS)
        self._idle_wake_cycles = self.costs.total(IDLE_WAKE_OPS)
        self._clock_read_cycles = self.costs.cycles("fw_clock_read")
        self._watchdog_arm_cycles = self.costs.cycles("fw_watchdog_arm")
        self.period_cycles = s.loop_period_cycles
        self._compa_period = s.timer1_ticks_per_loop * s.timer1_prescaler
        self._watchdog_ticks = s.imu_watchdog_periods * self.period_cycles // s.timer1_prescaler
        self._log_start_cycle = s.log_start_delay_ms * (s.f_cpu_hz // 1000)
        self._log_tail_ticks = s.ms_to_timer1_ticks(s.log_tail_ms)
        self._log_check_cycles = self.logger.check_cycles
        self._log_record_cycles = self.costs.total(LOG_RECORD_OPS)
        # the firmware's own ISR bodies on the chip's request lines
        self.register(_PpmCaptureIsr(self))
        self._timer_paced = s.pacing == "timer"
        self._watchdog_isr = _WatchdogIsr(self)
        if self._timer_paced:
            self.register(_LoopTimerIsr(self))
        else:
            self.register(self._watchdog_isr)
        self.reset()

    # ------------------------------------------------------------------------------ state
    def reset(self) -> None:
        """Power-on reset: the chip and every task to its initial state, time 0."""
        self.reset_chip()
        self.ppm.reset()
        self.imu_rx.reset()
        self.checks.reset()
        self.logger.reset()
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
        if self._timer_paced:
            self.timer1.ocr1a_match = self._compa_period
        # setup(): OCR1B = the watchdog's ticks, the first deadline (IMU pacing)
        self._watchdog_isr.arm(self._watchdog_ticks)
        self._flag = False
        self._flag_cycle = 0
        self.missed_ticks = 0
        self._next_tick_late = 0  # the arguments of the pending _END_START_TICK
        self._next_tick_sample: ImuSample | None = None
        # the tick's packet: the IMU-paced tick's, or the timer-paced parse's latest
        self._tick_sample: ImuSample | None = None
        self._tick_timer = False  # the tick in progress is timer-paced
        self._in_imu_task = False  # and its IMU task is still parsing
        self._stamp_deadline = False  # and is stamped with the watchdog's deadline
        self._boot_pending = self.logger.header
        self.booted_cycle: int | None = None
        self._last_tick_start = 0
        self._last_stamp = 0  # the last tick's firmware time (Timer1 ticks, not wrapped)
        self._idle_since = 0
        self._watchdog_deadline = -1
        self._pending_imu_cycles = 0
        self._pending_imu_bytes = 0
        self.imu: ImuSample | None = None
        self.ticks: list[TickRecord] = []
        # (start cycle of the tick, new state) each time the checks change the arming state
        # (firmware_model.checks: DISARMED, ARMED, FAILSAFE); it starts DISARMED
        self.state_changes: list[tuple[int, int]] = []
        self._state_prev = DISARMED
        self._ticks_done = 0
        # the tick in progress, from _start_tick to _end_tick (fields of its TickRecord)
        self._in_tick = False
        self._cur_start = 0
        self._cur_stamp = 0
        self._cur_late = 0
        self._cur_imu = 0
        self._cur_ppm = 0
        self._cur_checks = 0
        self._cur_control = 0
        self._cur_pwm = 0
        self._cur_log = 0
        self._cur_isr_at_start = 0
        self._cur_new_imu = False
        self._cur_imu_bytes = 0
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

    @property
    def unfinished_tick(self) -> tuple[int, bool] | None:
        """A tick still running: (its start cycle, whether its IMU task is still parsing), or
        None between ticks. One that has run for periods is stuck: a timer-paced IMU task
        reads until the RX ring is empty, which it never is when the bytes come faster than
        it parses them (a slow clock)."""
        if not self._in_tick:
            return None
        return self._cur_start, self._in_imu_task

    @property
    def capture_overwrites(self) -> int:
        """PPM captures lost: a second capture before the ISR read ICR1."""
        return self.timer1.capture_overwrites

    def _segment_done(self, code: int) -> None:
        """A work segment ended: what the firmware does at that moment (codes _END_*)."""
        if code == _END_WRITE_PWM:
            self._write_pwm()
        elif code == _END_COMMIT_LOG:
            self._commit_log()
        elif code == _END_TICK:
            self._end_tick()
        elif code == _END_START_TICK:
            self._start_tick(self._next_tick_late, self._next_tick_sample, False)
            self._next_tick_sample = None
        elif code == _END_BOOT_DONE:
            self._boot_done()
        elif code == _END_CLOCK_READ:
            self._clock_read()
        elif code == _END_TIMER_PARSE:
            self._timer_parse_on()
        elif code == _END_TICK_BODY:
            self._tick_body(self._cur_imu, self._cur_imu_bytes, self._tick_sample, 0)
            self._tick_sample = None

    def _idle_step(self, limit: int) -> bool:
        """Idle main loop: decide the next script. False when `limit` is reached first."""
        if self._boot_pending:
            return self._boot_step(limit)
        if self._timer_paced:
            if not self._flag:
                if not self._service_until(limit, lambda: self._flag):
                    return False
            self._flag = False
            late = self.now - self._flag_cycle
            self._start_tick(late if late > 0 else 0, None, timer=True)
            return True
        usart = self.usart
        rx = self.imu_rx
        # the watchdog: Timer1's compare B at the last tick's stamp + the watchdog's ticks, its
        # flag one timer tick after the match (tools/avr_firmware/flight_main.c)
        deadline = (self._last_stamp + self._watchdog_ticks + 1) * self._timer1_prescaler
        self._watchdog_deadline = deadline
        want = min(rx.needed(), usart.rx_capacity)
        if len(usart.rx_ring) < want:
            stop = deadline if deadline < limit else limit
            if not self._service_until(stop, want=want):
                if deadline <= limit and self.now >= deadline:
                    if usart.rx_ring:
                        # the C parsed the bytes that came before the deadline as they came;
                        # its tick runs once that work is done (at once if it was)
                        self._idle_parse(watchdog=True)
                    else:
                        self._start_tick(0, None, timer=False)
                    return True
                return False
        self._idle_parse(watchdog=False)
        return True

    def _idle_parse(self, watchdog: bool) -> None:
        """The IMU-paced idle loop parses the RX ring's bytes up to the end of a good packet;
        queue the work that could not hide in the gaps between the bytes, then the tick when a
        packet completed (or, `watchdog`, the watchdog's tick that is due)."""
        usart = self.usart
        rx = self.imu_rx
        data, times = usart.rx_take()
        cycles, samples, consumed = rx.feed(data, stop_after_packet=True)
        if consumed < len(data):
            usart.rx_unread(data[consumed:], times[consumed:])
        # the idle loop parses each byte as it comes, not in a kl_vn_task run: its own per-byte
        # cost instead of the task's per-run one
        cycles += consumed * self._idle_byte_cycles - rx.feed_overhead
        if cycles < 0:
            cycles = 0
        self._pending_imu_cycles += cycles
        self._pending_imu_bytes += consumed
        last_put = times[consumed - 1] if consumed else self.now
        late = self.now - last_put if self.now > last_put else 0
        first_put = times[0] if times else self.now
        hidden = last_put - (first_put if first_put > self._idle_since else self._idle_since)
        if hidden < 0:  # bytes that waited in the ring through boot: none of the work hid
            hidden = 0
        visible = cycles - hidden if cycles - hidden > 0 else 0
        # what follows the chunk's last byte cannot hide: waking from the poll (with that
        # byte's share of the loop's own cost), then what the byte set off (its parse and a
        # packet's decode, or the resync after a bad one)
        tail = self._idle_wake_cycles + rx.tail_cycles
        if visible < tail:
            visible = tail
        if samples:
            self._next_tick_late = late
            self._next_tick_sample = samples[-1]
            self._script.append([visible, _END_START_TICK])
        elif watchdog:
            # the work ends `visible` after the last byte came; the deadline (now) is later
            left = last_put + visible - self.now
            if left > 0:  # busy as it passed: the tick when the parse ends, on the clock
                self._next_tick_late = 0
                self._next_tick_sample = None
                self._script.append([left, _END_START_TICK])
            else:  # waiting: the tick at the deadline
                self._start_tick(0, None, timer=False)
        else:
            self._idle_since = self.now
            self._script.append([visible, _END_NOTHING])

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
        # setup() reads the clock and arms the watchdog from it
        self._last_stamp = (self.now + self._clock_read_cycles) // self._timer1_prescaler
        self._watchdog_isr.arm(self._last_stamp + self._watchdog_ticks)
        self._idle_since = self.now
        # bytes that piled up during boot are stale; the parser sees them as they are
        if self._timer_paced:
            self._flag = False

    # ------------------------------------------------------------------------------ a tick

    def _start_tick(self, late: int, sample: ImuSample | None, timer: bool) -> None:
        """Begin a tick now (`late` cycles after its trigger): it reads the firmware clock
        first (_clock_read), then runs the six tasks' logic and queues their work."""
        start = self.now
        self._last_tick_start = start
        self._cur_start = start
        self._cur_late = late
        if late:
            self.ticks_late += 1
        self._cur_isr_at_start = self.interrupts.isr_cycles
        self._in_tick = True
        self._tick_sample = sample
        self._tick_timer = timer
        # a watchdog tick the loop waited for is stamped with its deadline
        self._stamp_deadline = sample is None and not timer and start == self._watchdog_deadline
        # the clock is read a few cycles into the tick (fw_clock_read), and an ISR that comes
        # first delays the read: the stamp is the clock when that segment ends
        self._script.append([self._clock_read_cycles, _END_CLOCK_READ])

    def _clock_read(self) -> None:
        """The tick's clock read: its stamp, then (1) the IMU task."""
        if self._stamp_deadline:
            stamp = self._last_stamp + self._watchdog_ticks
        else:
            stamp = self.now // self._timer1_prescaler
        self._last_stamp = stamp
        self._cur_stamp = stamp & _U32
        # tick(): watchdog_arm(now), its OCR1B written fw_watchdog_arm cycles after the read
        self._watchdog_isr.arm(stamp + self._watchdog_ticks, self.now + self._watchdog_arm_cycles)
        sample = self._tick_sample
        if self._tick_timer:
            # kl_vn_task reads the ring until it finds it empty, and bytes go on arriving while
            # it parses: the tick's other tasks wait for the parse's end (_timer_parse_on)
            data, _times = self.usart.rx_take()
            cycles, samples, imu_bytes = self.imu_rx.feed(data)
            self._tick_sample = samples[-1] if samples else None
            self._cur_imu = cycles
            self._cur_imu_bytes = imu_bytes
            self._in_imu_task = True
            self._script.append([cycles, _END_TIMER_PARSE])
            return
        self._tick_sample = None
        self._tick_body(self._pending_imu_cycles, self._pending_imu_bytes, sample, -1)

    def _timer_parse_on(self) -> None:
        """The timer-paced IMU task has parsed what it read: the bytes that came meanwhile are
        read on (one kl_vn_task run, so no second call's overhead); once the ring is empty,
        the tick's other tasks follow the loop's own work."""
        data, _times = self.usart.rx_take()
        if data:
            rx = self.imu_rx
            cycles, samples, n = rx.feed(data)
            cycles -= rx.feed_overhead
            if samples:
                self._tick_sample = samples[-1]
            self._cur_imu += cycles
            self._cur_imu_bytes += n
            self._script.append([cycles, _END_TIMER_PARSE])
            return
        self._in_imu_task = False
        loop = self._loop_cycles + (self._loop_imu_cycles if self._tick_sample is not None else 0)
        self._cur_imu += loop
        # the clock read's cycles, part of the loop's, have run
        left = loop - self._clock_read_cycles
        self._script.append([left if left > 0 else 0, _END_TICK_BODY])

    def _tick_body(self, imu_cycles: int, imu_bytes: int, sample: ImuSample | None,
                   imu_time: int) -> None:
        """Tasks (2)-(6) of the tick `_start_tick` began, their logic run now, and their work
        segments queued. `imu_cycles` is the IMU task's charge; `imu_time` what of it is still
        to run (-1: the IMU-paced tick's loop overhead, its parse having run in the idle
        loop)."""
        start = self._cur_start
        now_ticks = self._cur_stamp
        late = self._cur_late
        if imu_time < 0:
            loop_cycles = self._loop_cycles + (self._loop_imu_cycles if sample is not None else 0)
            imu_cycles += loop_cycles
            # the clock read's cycles, part of the loop's, have run
            imu_time = loop_cycles - self._clock_read_cycles
            if imu_time < 0:
                imu_time = 0
        self._pending_imu_cycles = 0
        self._pending_imu_bytes = 0
        checks = self.checks
        if sample is not None:
            self.imu = sample
            checks.imu_packet(now_ticks)
        # (2) PPM
        ppm = self.ppm
        ppm_cycles = ppm.poll(now_ticks) + self._ppm_task_cycles
        ch = ppm.channels_us
        thr = ch[self._thr_ch]
        ail = ch[self._ail_ch]
        ele = ch[self._ele_ch]
        rud = ch[self._rud_ch]
        ppm_lost = ppm.lost
        # (3) checks
        checks_cycles = checks.update(now_ticks, ppm_lost, thr, rud)
        if checks.state != self._state_prev:  # rare: a trace's armed and failsafe lines
            self._state_prev = checks.state
            self.state_changes.append((start, checks.state))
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
        control_cycles = self._setpoint_cycles
        if enabled and (ground_idle or not self._armed_prev):
            pid_roll.reset()
            pid_pitch.reset()
            pid_yaw.reset()
            self.mapper.reset_heading(imu.yaw if imu is not None else 0)
            control_cycles += self._reset_heading_cycles
        self._armed_prev = enabled
        sp_roll, sp_pitch, sp_yaw, sp_throttle = self.mapper.update_values(thr, ail, ele, rud)
        if imu is not None:
            u_roll = pid_roll.step(sp_roll, imu.roll, imu.p)
            u_pitch = pid_pitch.step(sp_pitch, imu.pitch, imu.q)
            u_yaw = pid_yaw.step(sp_yaw, imu.yaw, imu.r)
            if self._roll_reversed:
                u_roll = -u_roll
            if self._pitch_reversed:
                u_pitch = -u_pitch
            if self._yaw_reversed:
                u_yaw = -u_yaw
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
        control_cycles += ((self._mix_cycles if enabled else self._mix_disarmed_cycles)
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
        self._cur_imu = imu_cycles
        self._cur_ppm = ppm_cycles
        self._cur_checks = checks_cycles
        self._cur_control = control_cycles
        self._cur_pwm = pwm_cycles
        self._cur_log = log_cycles
        self._cur_new_imu = sample is not None
        self._cur_imu_bytes = imu_bytes
        self._cur_compare = compare
        self._cur_record = record
        self.meter.charge_each(TASKS, [imu_cycles, ppm_cycles, checks_cycles, control_cycles,
                                       pwm_cycles, log_cycles])
        script = self._script
        script.append([imu_time + ppm_cycles + checks_cycles + control_cycles, _END_NOTHING])
        script.append([pwm_cycles, _END_WRITE_PWM])  # this tick's _cur_compare
        script.append([log_cycles, _END_COMMIT_LOG])  # and _cur_record
        script.append([0, _END_TICK])

    def _write_pwm(self) -> None:
        """End of the tick's "pwm" segment: its four compare values go to the OCRs."""
        # the four channels written out (a loop over the tuple is generic iteration compiled)
        pwm = self.pwm
        now = self.now
        c0, c1, c2, c3 = self._cur_compare
        pwm.write(0, c0, now)
        pwm.write(1, c1, now)
        pwm.write(2, c2, now)
        pwm.write(3, c3, now)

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
                                     self._cur_log, isr, self._cur_new_imu, self._cur_imu_bytes))
        if end - start > self.period_cycles:
            self.overruns += 1
        self._ticks_done += 1
        self._idle_since = end
        self._in_tick = False

    # ------------------------------------------------------------------------------ outputs


class _PpmCaptureIsr(InterruptSource):
    """TIMER1_CAPT: the PPM decoder's capture ISR on each selected ICP1 edge."""

    def __init__(self, fw: FlightFirmware) -> None:
        super().__init__(_V_CAPT)
        self.timer1 = fw.timer1
        self.decoder = fw.ppm
        self.ic = fw.interrupts

    def request(self) -> int:
        return self.timer1.capture_request()

    def run(self, start: int) -> int:
        request, icr = self.timer1.take_capture(start)
        return self.ic.service(request, _V_CAPT, self.decoder.capture(icr))


class _WatchdogIsr(InterruptSource):
    """TIMER1_COMPB (IMU pacing): the IMU watchdog's compare. Each tick re-arms it (OCR1B = its
    stamp + the watchdog's ticks, the flag cleared); not re-armed, OCR1B matches again every
    65,536 Timer1 ticks, as during the boot's wait for the logger. Its ISR only sets
    watchdog_due, for which the idle loop's deadline stands: here it is its cycles."""

    def __init__(self, fw: FlightFirmware) -> None:
        super().__init__(_V_COMPB)
        self.ic = fw.interrupts
        self.prescaler = fw._timer1_prescaler
        self.cost = fw._compb_isr
        self.match_tick = 0  # the Timer1 tick (not wrapped) at which TCNT1 next equals OCR1B
        self._next_match = 0  # a re-arm not yet written: its match tick, and its cycle
        self._rearm_cycle = -1

    def arm(self, match_tick: int, at_cycle: int = -1) -> None:
        """OCR1B set for `match_tick`, the pending flag cleared; `at_cycle`: written then,
        not now (an old match before it still runs the ISR)."""
        if at_cycle < 0:
            self.match_tick = match_tick
            self._rearm_cycle = -1
        else:
            self._next_match = match_tick
            self._rearm_cycle = at_cycle

    def request(self) -> int:
        # OCF1B is set one timer tick after TCNT1 == OCR1B (datasheet)
        r = (self.match_tick + 1) * self.prescaler
        if 0 <= self._rearm_cycle <= r:  # the re-arm comes first: the old match never fires
            self.match_tick = self._next_match
            self._rearm_cycle = -1
            r = (self.match_tick + 1) * self.prescaler
        return r

    def run(self, start: int) -> int:
        end = self.ic.service(self.request(), _V_COMPB, self.cost)
        self.match_tick += 0x10000
        return end


class _LoopTimerIsr(InterruptSource):
    """TIMER1_COMPA (timer pacing): OCR1A += one loop period, and the tick flag set."""

    def __init__(self, fw: FlightFirmware) -> None:
        super().__init__(_V_COMPA)
        self.fw = fw
        self.timer1 = fw.timer1
        self.ic = fw.interrupts
        self.period = fw._compa_period
        self.cost = fw._compa_isr
        self.missed_cost = fw._compa_missed_isr

    def request(self) -> int:
        return self.timer1.ocr1a_match

    def run(self, start: int) -> int:
        t1 = self.timer1
        fw = self.fw
        end = self.ic.service(t1.ocr1a_match, _V_COMPA,
                              self.missed_cost if fw._flag else self.cost)
        t1.ocr1a_match += self.period
        if fw._flag:
            fw.missed_ticks += 1
        else:
            fw._flag = True
            fw._flag_cycle = end
        return end
