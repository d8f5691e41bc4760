import struct

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.flight.commands import CommandTracker
from companion.flight.records import AckResult
from companion.runtime.flightlog import CSV_FIELDS, CycleCsv, TlogWriter


def test_command_retries_are_bounded_and_acks_stop_them():
    c = CommandTracker(retry_s=1.0, max_attempts=3)
    make = lambda: "msg"
    assert c.want(0.0, 400, make) == "msg"
    assert c.want(0.5, 400, make) is None          # not yet due
    assert c.want(1.0, 400, make) == "msg"
    assert c.want(2.0, 400, make) == "msg"
    assert c.want(3.0, 400, make) is None          # 3 attempts made
    assert not c.exhausted(400, 2.5) and c.exhausted(400, 3.0)
    c.on_ack(400, AckResult.IN_PROGRESS)           # still pending
    assert c.result(400) is None
    c.on_ack(400, AckResult.ACCEPTED)
    assert c.result(400) is AckResult.ACCEPTED
    c.on_ack(511, AckResult.ACCEPTED)
    assert c.acks_unmatched == 1
    assert c.want(3.5, 400, make, tag=(2,)) == "msg"   # a different request replaces it


def test_tlog_is_readable_by_pymavlink(tmp_path):
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    w = TlogWriter(tmp_path / "x.tlog")
    for k in range(5):
        w.write(1.7e9 + k, mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3).pack(mav))
    w.close()
    raw = (tmp_path / "x.tlog").read_bytes()
    assert struct.unpack(">Q", raw[:8])[0] == int(1.7e9 * 1e6)
    log = mavutil.mavlink_connection(str(tmp_path / "x.tlog"))
    got = []
    while (m := log.recv_match()) is not None:
        got.append(m)
    assert len(got) == 5 and got[0].get_type() == "HEARTBEAT"
    assert abs(got[4]._timestamp - (1.7e9 + 4)) < 1e-3


def test_csv_rows_and_flush(tmp_path):
    c = CycleCsv(tmp_path / "c.csv", flush_interval_s=1.0)
    nan3 = (float("nan"),) * 3
    for k in range(120):
        c.row(k * 0.02, "track", (1, 2, 3), (1, 2, 3), (0, 0, 0), (0.0,) * 7, (0, 0, 0), False, 0.02, "track")
    text = (tmp_path / "c.csv").read_text()   # flushed after 1 s of rows, before close
    assert text.startswith(",".join(CSV_FIELDS)) and text.count("\n") >= 50
    c.row(3.0, "hold", nan3, nan3, nan3, (0.0,) * 7, (0, 0, 0), True, 0.02, "hold")
    c.close()
    last = (tmp_path / "c.csv").read_text().splitlines()[-1].split(",")
    assert last[1] == "hold" and last[2] == "nan" and last[21:24] == ["nan"] * 3 and last[24] == "1"
