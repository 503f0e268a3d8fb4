"""Servo firmware behaviour of the fake bus (control table, errors, watchdog, faults, motion),
through raw instruction packets with a simulated clock."""

import math

import mujoco
import numpy as np
import pytest

from hw import protocol as p
from hw import units
from hw.config import default_config
from hw.fake.bus import FakeBus
from hw.fake.faults import Faults, parse_faults
from styler.errors import InputError
from styler.robot.arm import JOINTS, load_arm
from styler.robot.servos import SERVOS

GOAL, PRESENT, TORQUE, WATCHDOG, HW_ERROR = 116, 132, 64, 98, 70
SHUTDOWN, RETURN_DELAY, SRL, MODE, MAX_LIMIT = 63, 9, 68, 11, 48


class Host:
    """Sends instruction packets to a FakeBus at simulated times."""

    def __init__(self, bus: FakeBus, t: float = 1.0):
        self.bus, self.t = bus, t

    def send(self, servo_id, inst, params=b"", dt=0.001):
        self.t += dt
        (packet,) = p.PacketReader().feed(p.encode_instruction(servo_id, inst, bytes(params)))
        return self.bus.handle(packet, self.t)

    def statuses(self, *args, **kw):
        return [p.decode_status(r.packet) for r in self.send(*args, **kw)]

    def write(self, servo_id, address, value, size, **kw):
        data = int(value).to_bytes(size, "little", signed=value < 0)
        replies = self.statuses(servo_id, p.WRITE, address.to_bytes(2, "little") + data, **kw)
        return replies[0].error if replies else None

    def read(self, servo_id, address, size, signed=True, **kw):
        params = address.to_bytes(2, "little") + size.to_bytes(2, "little")
        (status,) = self.statuses(servo_id, p.READ, params, **kw)
        return status.error, int.from_bytes(status.params, "little", signed=signed)

    def wait(self, seconds, step=0.01):
        end = self.t + seconds
        while self.t < end:
            self.t = min(end, self.t + step)
            self.bus.tick(self.t)


def make(ids=range(1, 10), faults=None, **kw):
    return Host(FakeBus(default_config(), ids, faults=faults, start=0.0, **kw))


def test_ping_replies_model_number_and_firmware():
    host = make()
    for k, servo_id in enumerate(range(1, 10)):
        (status,) = host.statuses(servo_id, p.PING)
        model = load_arm().servos[k].model_number
        assert status.id == servo_id and status.error == 0
        assert status.params[:2] == model.to_bytes(2, "little")
        assert status.params[2] >= 38  # firmware with Bus Watchdog
    assert host.statuses(42, p.PING) == []
    replies = host.statuses(p.BROADCAST_ID, p.PING)
    assert sorted(s.id for s in replies) == list(range(1, 10))


def test_read_present_position_matches_the_joint_angle():
    host = make()
    host.wait(2.0)  # the unpowered arm settles (the chest's spring rests it on its back stop)
    q = host.bus.motion.positions()
    for k, servo_id in enumerate(range(1, 10)):
        error, ticks = host.read(servo_id, PRESENT, 4)
        assert error == 0
        assert abs(ticks - (2048 + q[k] * 4096 / (2 * math.pi))) <= 1.0


def test_error_codes():
    host = make()
    assert host.write(1, TORQUE, 2, 1) == p.ERR_DATA_RANGE
    assert host.write(1, MODE, 2, 1) == p.ERR_DATA_RANGE  # no operating mode 2
    assert host.write(7, MODE, 0, 1) == p.ERR_DATA_RANGE  # XL430: no current mode
    assert host.write(1, 104, 10_000, 4) == p.ERR_DATA_RANGE  # beyond Velocity Limit
    assert host.write(1, PRESENT, 100, 4) == p.ERR_ACCESS  # read-only
    assert host.write(1, 0, 1000, 2) == p.ERR_ACCESS  # model number
    assert host.write(1, 66, 0, 1) == p.ERR_ACCESS  # no item there
    assert host.write(1, GOAL, 2048, 2) == p.ERR_DATA_LENGTH  # half an item
    assert host.statuses(1, p.READ, b"\x84\x00\x04")[0].error == p.ERR_DATA_LENGTH
    assert host.statuses(1, p.PING, b"\x00")[0].error == p.ERR_DATA_LENGTH
    assert host.statuses(1, 0x77)[0].error == p.ERR_INSTRUCTION
    assert host.statuses(1, p.READ, b"\xf0\x00\x10\x00")[0].error == p.ERR_ACCESS
    assert host.read(1, TORQUE, 1) == (0, 0)  # nothing above took effect


def test_eeprom_is_locked_while_torque_is_on():
    host = make()
    assert host.write(2, RETURN_DELAY, 0, 1) == 0
    assert host.read(2, RETURN_DELAY, 1) == (0, 0)
    assert host.write(2, TORQUE, 1, 1) == 0
    assert host.write(2, RETURN_DELAY, 100, 1) == p.ERR_ACCESS
    assert host.write(2, MAX_LIMIT, 3000, 4) == p.ERR_ACCESS
    assert host.read(2, RETURN_DELAY, 1) == (0, 0)
    assert host.write(2, TORQUE, 0, 1) == 0
    assert host.write(2, RETURN_DELAY, 100, 1) == 0


def test_goal_outside_position_limits_is_a_limit_error_and_ignored():
    host = make()
    assert host.write(3, MAX_LIMIT, 3000, 4) == 0
    assert host.write(3, TORQUE, 1, 1) == 0
    before = host.read(3, GOAL, 4)[1]
    assert host.write(3, GOAL, 3500, 4) == p.ERR_DATA_LIMIT
    assert host.read(3, GOAL, 4) == (0, before)
    assert host.write(3, GOAL, 2900, 4) == 0
    # extended position mode has no limits but ±1,048,575
    assert host.write(3, TORQUE, 0, 1) == 0
    assert host.write(3, MODE, 4, 1) == 0
    assert host.write(3, GOAL, 3500, 4) == 0
    assert host.write(3, GOAL, 1_048_576, 4) == p.ERR_DATA_RANGE


def test_torque_on_holds_the_present_position():
    host = make()
    host.wait(0.5)
    present = host.read(5, PRESENT, 4)[1]
    assert host.write(5, TORQUE, 1, 1) == 0
    assert host.read(5, GOAL, 4) == (0, present)


def test_status_return_level_and_broadcast_writes():
    host = make()
    assert host.write(4, SRL, 1, 1) is None  # the new level already decides this reply
    assert host.read(4, SRL, 1) == (0, 1)
    assert host.write(4, 65, 1, 1) is None  # no status for writes at level 1
    assert host.read(4, 65, 1) == (0, 1)
    assert host.write(4, SRL, 0, 1) is None
    assert host.send(4, p.READ, b"\x41\x00\x01\x00") == []
    assert len(host.send(4, p.PING)) == 1  # ping always answers
    assert host.send(p.BROADCAST_ID, p.WRITE, b"\x41\x00\x01") == []
    assert all(host.read(i, 65, 1) == (0, 1) for i in (1, 2, 3, 9))


def test_return_delay_time_sets_the_reply_delay():
    host = make()
    assert host.send(1, p.PING)[0].delay == pytest.approx(500e-6)  # default 250 × 2 µs
    host.write(1, RETURN_DELAY, 10, 1)
    assert host.send(1, p.PING)[0].delay == pytest.approx(20e-6)


def test_sync_read_replies_in_request_order_and_fast_read_is_one_packet():
    host = make()
    host.wait(0.2)
    order = [3, 1, 9, 2]
    replies = host.statuses(p.BROADCAST_ID, p.SYNC_READ, b"\x84\x00\x04\x00" + bytes(order))
    assert [s.id for s in replies] == order
    single = {i: host.read(i, PRESENT, 4)[1] for i in order}  # read a few ms later
    synced = {s.id: int.from_bytes(s.params, "little", signed=True) for s in replies}
    assert synced.keys() == single.keys()
    assert all(abs(synced[i] - single[i]) <= 2 for i in order)
    (fast,) = host.send(p.BROADCAST_ID, p.FAST_SYNC_READ, b"\x84\x00\x04\x00" + bytes(order))
    packet = fast.packet
    assert packet[4] == p.BROADCAST_ID and len(packet) == 8 + 8 * len(order)
    for n, servo_id in enumerate(order):
        segment = packet[8 + 8 * n:16 + 8 * n]
        assert segment[1] == servo_id
        assert abs(int.from_bytes(segment[2:6], "little", signed=True) - single[servo_id]) <= 2
    # a missing servo cuts the chain: the LEN field promises more than arrives
    (cut,) = host.send(p.BROADCAST_ID, p.FAST_SYNC_READ, b"\x84\x00\x04\x00" + bytes([1, 77, 2]))
    assert (cut.packet[5] | cut.packet[6] << 8) == 1 + 3 * 8 and len(cut.packet) == 8 + 8


def test_sync_and_bulk_writes_reach_each_servo():
    host = make()
    params = b"\x41\x00\x01\x00" + bytes([2, 1, 5, 1])
    assert host.send(p.BROADCAST_ID, p.SYNC_WRITE, params) == []
    assert [host.read(i, 65, 1)[1] for i in (1, 2, 5)] == [0, 1, 1]
    bulk = bytes([3, 0x41, 0, 1, 0, 1, 4, 0x09, 0, 1, 0, 7])
    assert host.send(p.BROADCAST_ID, p.BULK_WRITE, bulk) == []
    assert host.read(3, 65, 1)[1] == 1 and host.read(4, RETURN_DELAY, 1)[1] == 7
    reads = bytes([4, 0x09, 0, 1, 0, 3, 0x41, 0, 1, 0])
    replies = host.statuses(p.BROADCAST_ID, p.BULK_READ, reads)
    assert [(s.id, s.params) for s in replies] == [(4, b"\x07"), (3, b"\x01")]


def test_reg_write_waits_for_action():
    host = make()
    assert host.statuses(6, p.REG_WRITE, b"\x41\x00\x01")[0].error == 0
    assert host.read(6, 69, 1) == (0, 1)
    assert host.read(6, 65, 1) == (0, 0)
    assert host.send(p.BROADCAST_ID, p.ACTION) == []
    assert host.read(6, 65, 1) == (0, 1)
    assert host.read(6, 69, 1) == (0, 0)


def test_factory_reset_needs_torque_off_and_keeps_what_it_says():
    host = make()
    host.write(6, RETURN_DELAY, 0, 1)
    host.write(6, TORQUE, 1, 1)
    assert host.statuses(6, p.FACTORY_RESET, b"\x02")[0].error == p.ERR_ACCESS
    host.write(6, TORQUE, 0, 1)
    assert host.statuses(6, p.FACTORY_RESET, b"\x02")[0].error == 0
    assert host.read(6, RETURN_DELAY, 1, signed=False) == (0, 250)
    assert host.read(6, 7, 1) == (0, 6)


def test_watchdog_trip_stops_the_servo_and_refuses_goals_until_cleared():
    host = make()
    host.write(8, TORQUE, 1, 1)
    host.write(8, 112, 20, 4)  # Profile Velocity 0.48 rad/s: 300 ticks take about 1 s
    host.write(8, WATCHDOG, 5, 1)  # 100 ms
    start = host.read(8, PRESENT, 4)[1]
    assert host.write(8, GOAL, start + 300, 4) == 0
    host.wait(0.05)
    assert host.read(8, WATCHDOG, 1) == (0, 5)  # 50 ms of silence: fine
    host.wait(0.15)  # silence beyond 100 ms
    moving_when_tripped = host.bus.servo(8).get("present_position")
    assert host.read(8, WATCHDOG, 1) == (0, -1)
    assert host.read(8, WATCHDOG, 1, signed=False) == (0, 0xFF)
    assert host.read(8, TORQUE, 1) == (0, 1)  # torque stays on
    assert host.write(8, GOAL, start, 4) == p.ERR_DATA_RANGE
    assert host.write(8, 104, 0, 4) == p.ERR_DATA_RANGE
    assert host.write(8, WATCHDOG, 10, 1) == 0
    assert host.read(8, WATCHDOG, 1) == (0, -1)  # only 0 clears it
    host.wait(0.3, step=0.02)
    held = host.read(8, PRESENT, 4)[1]
    assert abs(held - moving_when_tripped) <= 30  # it stopped; it did not go to the goal
    assert abs(held - (start + 300)) > 60
    assert host.write(8, WATCHDOG, 0, 1) == 0
    assert host.write(8, GOAL, start + 300, 4) == 0
    host.wait(1.5, step=0.02)
    assert abs(host.read(8, PRESENT, 4)[1] - (start + 300)) < 40


def test_watchdog_is_idle_while_torque_is_off():
    host = make()
    host.write(8, WATCHDOG, 1, 1)
    host.wait(0.5)
    assert host.read(8, WATCHDOG, 1) == (0, 1)


def test_overload_fault_turns_torque_off_until_reboot():
    host = make(faults=parse_faults(["overload=3@0.5"]))
    host.write(3, TORQUE, 1, 1)
    host.wait(0.4)
    assert host.read(3, TORQUE, 1) == (0, 1)
    host.wait(0.2)
    error, value = host.read(3, HW_ERROR, 1)
    assert error == p.ALERT and value == 0x20
    assert host.read(3, TORQUE, 1) == (p.ALERT, 0)
    assert host.statuses(3, p.PING)[0].error == p.ALERT  # every status carries the alert
    assert host.write(3, TORQUE, 1, 1) == p.ALERT | p.ERR_RESULT_FAIL
    assert host.statuses(4, p.PING)[0].error == 0  # the others are fine
    assert host.statuses(3, p.REBOOT)[0].error == p.ALERT  # replies, then restarts
    assert host.send(3, p.PING) == []  # booting
    host.wait(0.2)
    assert host.read(3, HW_ERROR, 1) == (0, 0)
    assert host.read(3, TORQUE, 1) == (0, 0)
    assert host.write(3, TORQUE, 1, 1) == 0


def test_overload_not_in_shutdown_keeps_torque_on():
    host = make(faults=Faults(overloads=((2, 0.1),)))
    assert host.write(2, SHUTDOWN, 0x04, 1) == 0
    host.write(2, TORQUE, 1, 1)
    host.wait(0.2)
    assert host.read(2, TORQUE, 1) == (p.ALERT, 1)


def test_drop_fault_silences_one_servo():
    host = make(faults=parse_faults(["drop=2@0.1"]))
    host.write(2, TORQUE, 1, 1)
    assert len(host.send(2, p.PING)) == 1
    host.wait(0.2)
    assert host.send(2, p.PING) == []
    assert len(host.send(1, p.PING)) == 1


def test_corrupt_fault_breaks_every_reply():
    host = make(faults=parse_faults(["corrupt=1.0"]), seed=1)
    for _ in range(20):
        (reply,) = host.send(1, p.PING)
        with pytest.raises(ValueError):
            p.decode_status(reply.packet)


@pytest.mark.parametrize("spec", ["drop=2", "drop=x@1", "overload=300@1", "corrupt=2",
                                  "delay=-1", "delay=1e9", "jam=1", "corrupt", "drop=1@nan"])
def test_bad_fault_specs(spec):
    with pytest.raises(InputError):
        parse_faults([spec])


def test_faults_parse():
    f = parse_faults(["drop=3@1.5,delay=2", "corrupt=0.25", "overload=9@0"])
    assert f.drops == ((3, 1.5),) and f.overloads == ((9, 0.0),)
    assert f.corrupt == 0.25 and f.delay == pytest.approx(0.002)
    with pytest.raises(InputError, match="not on the bus"):
        FakeBus(default_config(), [1, 2], faults=f)


# ---- motion: MuJoCo-backed present values -------------------------------------------------

def test_goals_are_reached_within_the_speed_limit():
    host = make()
    for i in range(1, 10):
        host.write(i, TORQUE, 1, 1)
    k = JOINTS.index("wrist_pron")  # turning the forearm: nothing in the way
    start = host.read(k + 1, PRESENT, 4)[1]
    goal = 2048 - round(1.2 * 4096 / (2 * math.pi))
    assert host.write(k + 1, GOAL, goal, 4) == 0
    top = 0
    for _ in range(50):
        host.wait(0.01, step=0.01)
        top = max(top, abs(host.read(k + 1, 128, 4)[1]))
    final = host.read(k + 1, PRESENT, 4)[1]
    assert abs(final - goal) < 0.05 * abs(goal - start)
    no_load = SERVOS["XL430-W250"].no_load_speed / units.RAD_S_PER_VELOCITY_UNIT
    assert 0.5 * no_load < top <= 1.02 * no_load


def test_profile_velocity_paces_the_trajectory():
    host = make()
    host.write(6, TORQUE, 1, 1)
    host.write(6, 112, 50, 4)  # 50 × 0.229 rpm = 1.199 rad/s
    start = host.read(6, 140, 4)[1]
    host.write(6, GOAL, start + 600, 4)
    host.wait(0.2, step=0.002)
    moved = host.read(6, 140, 4)[1] - start
    expected = 50 * 0.229 * 2 * math.pi / 60 * 0.2 * 4096 / (2 * math.pi)
    assert abs(moved - expected) <= 3


def test_present_current_shows_gravity():
    host = make()
    k = JOINTS.index("shoulder_abd")  # raising the arm sideways misses the table
    servo_id = k + 1
    for i in range(1, 10):
        host.write(i, TORQUE, 1, 1)
    pose = 2048 + round(1.2 * 4096 / (2 * math.pi))
    host.write(servo_id, GOAL, pose, 4)
    host.wait(2.0, step=0.05)
    current = host.read(servo_id, 126, 2)[1]
    # gravity torque at the reached pose, straight from MuJoCo's bias force at rest
    arm = load_arm()
    data = mujoco.MjData(arm.model)
    data.qpos[arm.qpos_index] = host.bus.motion.positions()
    mujoco.mj_forward(arm.model, data)
    tau = data.qfrc_bias[arm.dof_index[k]]
    xm540 = SERVOS["XM540-W270"]
    expected = tau / (xm540.voltage / xm540.no_load_speed) / xm540.current_unit
    assert host.bus.motion.positions()[k] > 1.0
    assert abs(tau) > 1.0
    assert current == pytest.approx(expected, rel=0.1)


def test_torque_off_is_limp():
    host = make()
    k = JOINTS.index("shoulder_abd")
    for i in range(1, 10):
        host.write(i, TORQUE, 1, 1)
    host.write(k + 1, GOAL, 2048 + round(1.0 * 4096 / (2 * math.pi)), 4)
    host.wait(1.5, step=0.05)
    raised = host.bus.motion.positions()[k]
    host.write(k + 1, TORQUE, 0, 1)
    host.wait(1.0, step=0.05)
    assert raised > 0.8
    # the arm sinks, slowed only by the joint's damping and friction
    assert host.bus.motion.positions()[k] < raised - 0.2
    assert np.isfinite(host.bus.motion.positions()).all()
