"""One emulated X-series servo: its control table memory and the firmware rules around it.

Reads and writes with the status error codes of Protocol 2.0 (access, data length, range and
limit errors), the EEPROM lock while torque is on, hardware errors and Shutdown, the Bus
Watchdog, registered writes, reboot and factory reset. Motion is not computed here: the servo
publishes a `Drive` (what its motor is asked to do) and takes `Feedback` (present values).
"""

from __future__ import annotations

from typing import NamedTuple

from hw import protocol as p
from hw.fake.control_table import ControlTable, Item

BAUD_CODES = {0: 9600, 1: 57600, 2: 115200, 3: 1_000_000, 4: 2_000_000, 5: 3_000_000,
              6: 4_000_000, 7: 4_500_000}
"""Baud Rate (8) register value → bits per second."""

OVERLOAD, ELECTRICAL_SHOCK, ENCODER, OVERHEATING, INPUT_VOLTAGE = 0x20, 0x10, 0x08, 0x04, 0x01
SHUTDOWN_BITS = OVERLOAD | ELECTRICAL_SHOCK | ENCODER | OVERHEATING | INPUT_VOLTAGE

WATCHDOG_UNIT = 0.020
"""Bus Watchdog (98) unit, seconds."""

WATCHDOG_TRIPPED = 0xFF
"""Bus Watchdog register value after a trip (−1 as a signed byte)."""

REBOOT_TIME = 0.1
"""Seconds a rebooting servo stays silent (an estimate: the e-manual gives no figure)."""

CLEAR_MULTI_TURN = bytes((0x01, 0x44, 0x58, 0x4C, 0x22))
"""Parameters of the Clear instruction that reset the multi-turn count."""

POSITION_CONTROL, EXTENDED_POSITION, CURRENT_POSITION = 3, 4, 5
CURRENT_CONTROL, VELOCITY_CONTROL, PWM_CONTROL = 0, 1, 16
GOAL_ITEMS = ("goal_pwm", "goal_current", "goal_velocity", "goal_position")
GOAL_LIMITS = {"goal_pwm": "pwm_limit", "goal_current": "current_limit",
               "goal_velocity": "velocity_limit"}
EXTENDED_RANGE = 1_048_575
DRIVE_INPUTS = frozenset((
    "torque_enable", "operating_mode", "homing_offset", "goal_velocity", "goal_current",
    "goal_pwm", "current_limit", "profile_velocity", "profile_acceleration", "position_p_gain"))
"""Items a `Drive` is made of besides Goal Position (which it always reads afresh)."""
INPUT_VOLTAGE_UNIT = 0.1
AMBIENT_TEMPERATURE = 30
"""Present Temperature reported, °C (no thermal model: the servo stays at this)."""


class Drive(NamedTuple):
    """What the servo asks of its motor now, in register units (positions without homing
    offset, i.e. the encoder's frame)."""

    torque: bool
    mode: int
    position: int  # ticks: goal, or where the servo stopped after a watchdog trip
    velocity: int  # Goal Velocity, 0.229 rpm units (0 after a watchdog trip)
    current: int  # Goal Current (current-based modes), register units
    pwm: int  # Goal PWM, 885 = 100 %
    current_limit: int
    profile_velocity: int
    profile_acceleration: int
    position_p_gain: int
    stopped: bool  # a watchdog trip: hold still


class Feedback(NamedTuple):
    """Present values from the motion model, in register units (encoder frame)."""

    position: int
    velocity: int
    current: int  # Present Current units, or Present Load (0.1 %) on models without sensing
    pwm: int
    position_trajectory: int
    velocity_trajectory: int


class VirtualServo:
    """One servo on the bus."""

    def __init__(self, table: ControlTable, servo_id: int, baud_code: int = 3):
        self.table = table
        self._mem = bytearray(table.size)
        self._initial_id = servo_id
        self._initial_baud = baud_code
        self.shutdown_latched = False
        self.last_rx = 0.0
        self.silent_until = float("-inf")
        self.torque_first_on: float | None = None
        self.drive_changed = True
        self.torque_on_event = False
        self._stop_position: int | None = None
        self._drive: Drive | None = None  # the last one made: valid but for its position
        self._registered: tuple[int, bytes] | None = None
        self._load_item = "present_current" if "present_current" in table else "present_load"
        self._codec = table.codecs
        self._spans = table.spans
        at = {name: table[name].address for name in (
            "id", "baud_rate", "return_delay_time", "torque_enable", "status_return_level",
            "hardware_error_status", "bus_watchdog")}
        self._id_at, self._baud_at = at["id"], at["baud_rate"]
        self._delay_at = at["return_delay_time"]
        self._torque_at, self._level_at = at["torque_enable"], at["status_return_level"]
        self._error_at, self._watchdog_at = at["hardware_error_status"], at["bus_watchdog"]
        self._pack_clock = table.packer(("realtime_tick", "moving"))
        self._pack_present = table.packer(("present_pwm", self._load_item, "present_velocity",
                                           "present_position", "velocity_trajectory",
                                           "position_trajectory"))
        self._reset_all()
        self._set("id", servo_id)
        self._set("baud_rate", baud_code)

    # ---- memory -------------------------------------------------------------------------

    def _reset_all(self) -> None:
        for item in self.table.items:
            self._set(item.name, item.default)
        self._set_constants()

    def _set_constants(self) -> None:
        self._set("present_input_voltage", round(self.table.model.voltage / INPUT_VOLTAGE_UNIT))
        self._set("present_temperature", AMBIENT_TEMPERATURE)

    def _reset_ram(self) -> None:
        position = self.get("present_position")
        for item in self.table.items:
            if not item.eeprom:
                self._set(item.name, item.default)
        self._set("present_position", position)
        self._set("goal_position", position)
        self._set_constants()
        self.shutdown_latched = False
        self._stop_position = None
        self._registered = None
        self.drive_changed = True

    def get(self, name: str) -> int:
        """An item's value (signed where the item is)."""
        address, unpack, _, _ = self._codec[name]
        return unpack(self._mem, address)[0]

    def _set(self, name: str, value: int) -> None:
        address, _, pack, mask = self._codec[name]
        pack(self._mem, address, int(value) & mask)
        if name in DRIVE_INPUTS:
            self._drive = None

    # one-byte unsigned items, read straight from memory
    @property
    def id(self) -> int:
        return self._mem[self._id_at]

    @property
    def baud(self) -> int:
        """Bits per second the servo listens at (Baud Rate register)."""
        return BAUD_CODES.get(self._mem[self._baud_at], 0)

    @property
    def status_return_level(self) -> int:
        return self._mem[self._level_at]

    @property
    def return_delay(self) -> float:
        """Return Delay Time in seconds (2 µs units)."""
        return 2e-6 * self._mem[self._delay_at]

    @property
    def torque(self) -> bool:
        return self._mem[self._torque_at] == 1

    @property
    def hardware_error(self) -> int:
        return self._mem[self._error_at]

    @property
    def watchdog_tripped(self) -> bool:
        return self._mem[self._watchdog_at] == WATCHDOG_TRIPPED

    def status_error(self, code: int = 0) -> int:
        """The ERR byte of a status packet: the code, plus the alert bit on a hardware error."""
        return code | (p.ALERT if self._mem[self._error_at] else 0)

    # ---- instructions -------------------------------------------------------------------

    def read(self, address: int, length: int) -> tuple[int, bytes]:
        """(error code, data) for a read of `length` bytes at `address`."""
        if length < 1 or address + length > len(self._mem):
            return p.ERR_ACCESS, b""
        return 0, bytes(self._mem[address:address + length])

    def write(self, address: int, data: bytes, now: float) -> int:
        """Write `data` at `address`; returns the error code (0 = done). All or nothing."""
        items, error = self._items_in(address, len(data))
        if error:
            return error
        codec = self._codec
        values = [(item, codec[item.name][1](data, item.address - address)[0])
                  for item in items]
        for item, _ in values:
            if not item.writable:
                return p.ERR_ACCESS
            if item.eeprom and self.torque:
                return p.ERR_ACCESS
        written = {i.name: v for i, v in values}
        for item, value in values:
            error = self._check(item, value, written)
            if error:
                return error
        for item, value in values:
            if item.name == "torque_enable" and value == 1 and self.shutdown_latched:
                return p.ERR_RESULT_FAIL
        for item, value in values:
            self._apply(item, value, now)
        return 0

    def _items_in(self, address: int, length: int) -> tuple[tuple[Item, ...], int]:
        """The items a write of `length` bytes at `address` covers, or an error code."""
        found = self._spans.get((address, length))
        if found is not None:
            return found
        first = self.table.at(address)
        if first is None:
            return (), p.ERR_ACCESS
        end = address + length
        items = tuple(i for i in self.table.items if address <= i.address < end)
        found = ((), p.ERR_DATA_LENGTH) if items[-1].end > end else (items, 0)
        if length <= self.table.size:  # a bounded memo: starts of items × plausible lengths
            self._spans[address, length] = found
        return found

    def _check(self, item: Item, value: int, written: dict[str, int]) -> int:
        def current(name: str) -> int:
            return written[name] if name in written else self.get(name)

        name = item.name
        if item.lo is not None and not item.lo <= value <= item.hi:
            return p.ERR_DATA_RANGE
        if name in GOAL_ITEMS:  # none of them has a fixed range
            if self.watchdog_tripped:
                return p.ERR_DATA_RANGE
            if name == "goal_position":
                if current("operating_mode") == POSITION_CONTROL:
                    if not current("min_position_limit") <= value <= current(
                            "max_position_limit"):
                        return p.ERR_DATA_LIMIT
                elif abs(value) > EXTENDED_RANGE:
                    return p.ERR_DATA_RANGE
            elif abs(value) > current(GOAL_LIMITS[name]):
                return p.ERR_DATA_RANGE
        elif name == "operating_mode":
            if value not in self.table.operating_modes:
                return p.ERR_DATA_RANGE
        elif name == "shutdown" and value & ~SHUTDOWN_BITS:
            return p.ERR_DATA_RANGE
        return 0

    def _apply(self, item: Item, value: int, now: float) -> None:
        name = item.name
        if name == "torque_enable" and value == 1 and not self.torque:
            self.torque_on_event = True
            self._set("goal_position", self.get("present_position"))
            if self.torque_first_on is None:
                self.torque_first_on = now
        if name == "bus_watchdog" and value == 0:
            self._set(name, 0)
        elif name == "bus_watchdog" and self.watchdog_tripped:
            return  # only 0 clears a trip
        self._set(name, value)
        if name in GOAL_ITEMS:
            self._stop_position = None
        self.drive_changed = True

    def reg_write(self, address: int, data: bytes) -> int:
        """Check and store a write for the next Action (same errors as `write`)."""
        items, error = self._items_in(address, len(data))
        if error:
            return error
        if any(not i.writable or (i.eeprom and self.torque) for i in items):
            return p.ERR_ACCESS
        self._registered = (address, bytes(data))
        self._set("registered_instruction", 1)
        return 0

    def action(self, now: float) -> int:
        """Carry out the registered write, if any."""
        if self._registered is None:
            return 0
        address, data = self._registered
        self._registered = None
        self._set("registered_instruction", 0)
        return self.write(address, data, now)

    def reboot(self, now: float) -> None:
        """Restart: RAM back to initial values (torque off, hardware error cleared)."""
        self._reset_ram()
        self.silent_until = now + REBOOT_TIME

    def factory_reset(self, option: int) -> int:
        """Reset the table (0xFF all, 0x01 all but ID, 0x02 all but ID and baud)."""
        if option not in (0x01, 0x02, 0xFF):
            return p.ERR_DATA_RANGE
        if self.torque:
            return p.ERR_ACCESS
        keep_id, keep_baud = self.id, self._mem[self.table["baud_rate"].address]
        position = self.get("present_position")
        self._reset_all()
        self._set("id", keep_id if option in (0x01, 0x02) else 1)
        self._set("baud_rate", keep_baud if option == 0x02 else self.table["baud_rate"].default)
        self._set("present_position", position)
        self._set("goal_position", position)
        self.shutdown_latched = False
        self.drive_changed = True
        return 0

    def clear(self, params: bytes) -> int:
        """The Clear instruction (multi-turn reset); positions here never leave one turn."""
        if len(params) != len(CLEAR_MULTI_TURN):
            return p.ERR_DATA_LENGTH
        if params != CLEAR_MULTI_TURN:
            return p.ERR_DATA_RANGE
        if self.get("moving"):
            return p.ERR_RESULT_FAIL
        return 0

    # ---- time ---------------------------------------------------------------------------

    def heard(self, now: float) -> None:
        """An instruction packet addressed to this servo arrived (feeds the bus watchdog)."""
        self.check_watchdog(now)
        self.last_rx = now

    def watchdog_due(self, now: float) -> bool:
        """Torque is on, the bus watchdog is set and the bus has been silent too long."""
        period = self._mem[self._watchdog_at]  # signed: 128..255 are negative (255 = tripped)
        return (0 < period < 128 and self._mem[self._torque_at] == 1
                and now - self.last_rx > period * WATCHDOG_UNIT)

    def check_watchdog(self, now: float) -> None:
        """Trip the bus watchdog when it is due (present values must be fresh)."""
        if self.watchdog_due(now):
            self._set("bus_watchdog", WATCHDOG_TRIPPED)
            self._stop_position = self.get("present_position") - self.get("homing_offset")
            self.drive_changed = True

    def hardware_fault(self, bits: int) -> None:
        """Set Hardware Error Status bits; those selected in Shutdown turn torque off."""
        self._set("hardware_error_status", self.hardware_error | bits)
        if bits & self.get("shutdown"):
            self._set("torque_enable", 0)
            self.shutdown_latched = True
            self.drive_changed = True

    # ---- motion interface ---------------------------------------------------------------

    def drive(self) -> Drive:
        """The motor command implied by the registers."""
        stopped = self._stop_position is not None
        position = (self._stop_position if stopped
                    else self.get("goal_position") - self.get("homing_offset"))
        last = self._drive
        if last is not None and last.stopped == stopped:
            if last.position != position:
                self._drive = last._replace(position=position)
            return self._drive
        limit = self.get("current_limit") if "current_limit" in self.table else 0
        self._drive = Drive(
            torque=self.torque,
            mode=self.get("operating_mode"),
            position=position,
            velocity=0 if stopped else self.get("goal_velocity"),
            current=self.get("goal_current") if "goal_current" in self.table else 0,
            pwm=self.get("goal_pwm"),
            current_limit=limit,
            profile_velocity=self.get("profile_velocity"),
            profile_acceleration=self.get("profile_acceleration"),
            position_p_gain=self.get("position_p_gain"),
            stopped=stopped,
        )
        return self._drive

    def update(self, feedback: Feedback, now: float) -> None:
        """Store present values (positions get the homing offset added, as the servo does)."""
        offset = self.get("homing_offset")
        mem = self._mem
        address, pack = self._pack_present
        pack(mem, address, feedback.pwm & 0xFFFF, feedback.current & 0xFFFF,
             feedback.velocity & 0xFFFFFFFF, (feedback.position + offset) & 0xFFFFFFFF,
             feedback.velocity_trajectory & 0xFFFFFFFF,
             (feedback.position_trajectory + offset) & 0xFFFFFFFF)
        address, pack = self._pack_clock
        pack(mem, address, int(now * 1000) % 32768,
             int(abs(feedback.velocity) > self.get("moving_threshold")))
