"""gcs signing: key store, MAVProxy-compatible passphrases, and links that sign with stored keys.

The vehicle is the in-test UDP responder, made to sign (and to refuse unsigned frames) with
pymavlink's own signing, so what the gcs sends is checked by the reference implementation.
"""

from __future__ import annotations

import hashlib
import os
import stat

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

import gcs.connection as connection
from gcs import signing
from gcs.cli import main
from gcs.connection import GcsError, UsageError, VehicleLink
from tests.unit.gcs.mavlink_responder import VEHICLE_SYSID, Responder

_M = mavlink2
KEY = bytes(range(1, 33))
CORRECT_HORSE_SHA256 = "4104d36f8da2c254349f85836793ebe029e0c957063a34c91c2e9203187b5631"


@pytest.fixture(autouse=True)
def config_dir(tmp_path, monkeypatch):
    monkeypatch.setenv(signing.CONFIG_ENV, str(tmp_path / "cfg"))
    monkeypatch.setattr(connection, "COMMAND_RETRY_S", 0.3)
    return tmp_path / "cfg"


def test_key_store_round_trips_with_owner_only_files(config_dir):
    assert signing.load_key(3) is None and signing.stored_sysids() == []
    path = signing.store_key(3, KEY)
    assert path == config_dir / "signing" / "3.key"
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    assert stat.S_IMODE(os.stat(path.parent).st_mode) == 0o700
    assert signing.load_key(3) == KEY and signing.stored_sysids() == [3]
    assert [p.name for p in path.parent.iterdir()] == ["3.key"]  # no tmp left behind
    assert signing.remove_key(3) and signing.load_key(3) is None and not signing.remove_key(3)


def test_corrupt_key_file_is_a_clear_error(config_dir):
    (config_dir / "signing").mkdir(parents=True)
    (config_dir / "signing" / "4.key").write_text("00ff\n")
    with pytest.raises(GcsError, match="corrupt signing key file"):
        signing.load_key(4)


def test_passphrase_key_is_mavproxys():
    """MAVProxy's `signing setup TEXT`: SHA-256 of the ASCII text (tests/e2e/test_signing.py
    shows the two tools then share the key on a live vehicle)."""
    assert signing.passphrase_key("correct horse").hex() == CORRECT_HORSE_SHA256
    assert signing.passphrase_key("x") == hashlib.sha256(b"x").digest()
    with pytest.raises(UsageError, match="ASCII"):
        signing.passphrase_key("clé")


@pytest.mark.parametrize(
    ("text", "match"), [("zz", "64 hex"), ("00" * 31, "32 bytes"), ("00" * 32, "all zero")]
)
def test_bad_hex_keys_are_usage_errors(text, match):
    with pytest.raises(UsageError, match=match):
        signing.parse_key_hex(text)


def test_show_prints_fingerprints_never_the_key_unless_asked(capsys):
    assert main(["signing", "show"]) == 0
    assert "no signing keys stored" in capsys.readouterr().out
    signing.store_key(7, KEY)
    assert main(["signing", "show"]) == 0
    out = capsys.readouterr().out
    assert signing.key_fingerprint(KEY) in out and KEY.hex() not in out
    assert main(["signing", "show", "--sysid", "7", "--reveal"]) == 0
    assert KEY.hex() in capsys.readouterr().out


def _signing_responder() -> Responder:
    vehicle = Responder()
    signing.sign_connection(vehicle.conn, KEY)  # signs, and refuses unsigned frames
    return vehicle


def test_links_sign_with_the_stored_key_of_the_first_vehicle_heard():
    signing.store_key(VEHICLE_SYSID, KEY)
    with _signing_responder() as vehicle:
        # The first datagram (unsigned, before the vehicle is known) only tells the responder
        # where we are; from the vehicle's first HEARTBEAT on, everything is signed.
        with vehicle.link() as link:
            assert link.conn.quadsitl_signing_sysid == VEHICLE_SYSID
            assert link.conn.mav.signing.sign_outgoing
            assert link.command(_M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == _M.MAV_RESULT_ACCEPTED
        assert vehicle.conn.mav.signing.goodsig_count > 0


def test_links_sign_from_the_first_packet_with_sysid():
    signing.store_key(VEHICLE_SYSID, KEY)
    with _signing_responder() as vehicle:
        link = VehicleLink.open(f"udpout:127.0.0.1:{vehicle.port}", sysid=VEHICLE_SYSID)
        with link:
            assert link.conn.mav.signing.sign_outgoing  # before anything was heard
            link.tick()
            link.wait_heartbeat()
            assert link.command(_M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == _M.MAV_RESULT_ACCEPTED
        assert vehicle.conn.mav.signing.reject_count == 0  # not one unsigned frame


def test_without_the_key_a_signing_vehicle_ignores_our_commands():
    with _signing_responder() as vehicle, vehicle.link(timeout_s=1.0) as link:
        with pytest.raises(GcsError, match="no COMMAND_ACK"):
            link.command(_M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert not any(t == "COMMAND_LONG" for t in vehicle.received)
        assert vehicle.conn.mav.signing.reject_count > 0


def test_a_stored_key_for_an_unsigned_vehicle_is_a_clear_error():
    signing.store_key(VEHICLE_SYSID, KEY)
    with (
        Responder() as vehicle,
        pytest.raises(GcsError, match="talks unsigned but a signing key is stored"),
    ):
        vehicle.link()
