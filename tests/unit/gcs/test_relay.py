"""The impairment model of `gcs relay`: statistics over seeded runs, and the relay's sockets."""

from __future__ import annotations

import itertools
import socket
import threading
import time

import numpy as np
import pytest

from gcs.cli import main
from gcs.relay import Endpoint, Impairment, ImpairmentConfig, Relay, parse_duration_s


def simulate(cfg: ImpairmentConfig, arrivals_s: list[float], seed: int = 7):
    """Feed datagrams (payload = their index) at the given times; return (t, index) deliveries."""
    model = Impairment(cfg, np.random.default_rng(seed))
    out: list[tuple[float, int]] = []

    def flush(until_s: float) -> None:
        while (t := model.next_due_s()) is not None and t <= until_s:
            out.extend((t, int.from_bytes(p, "big")) for p in model.due(t))

    for i, t in enumerate(arrivals_s):
        flush(t)
        model.submit(t, i.to_bytes(4, "big"))
        flush(t)
    flush(float("inf"))
    return model, out


def test_loss_rate_matches_the_configured_probability_over_many_datagrams():
    n = 20_000
    model, out = simulate(ImpairmentConfig(loss=0.3), [i * 0.001 for i in range(n)])
    rate = model.counters.dropped / n
    assert abs(rate - 0.3) < 0.012  # 3.7 sigma for binomial(20000, 0.3)
    assert model.counters.forwarded == len(out) == n - model.counters.dropped
    assert model.counters.received == n


def test_no_impairment_forwards_everything_immediately_and_in_order():
    arrivals = [i * 0.01 for i in range(500)]
    model, out = simulate(ImpairmentConfig(), arrivals)
    assert [i for _, i in out] == list(range(500))
    assert all(t == arrivals[i] for t, i in out)
    assert model.counters.dropped == model.counters.duplicated == model.counters.reordered == 0


def test_delay_and_jitter_stay_within_bounds_and_span_them():
    arrivals = [i * 0.1 for i in range(4000)]  # 100 ms apart: jitter never has to serialise
    _, out = simulate(ImpairmentConfig(delay_s=0.050, jitter_s=0.030), arrivals)
    delays = np.array([t - arrivals[i] for t, i in out])
    assert len(delays) == 4000
    assert delays.min() >= 0.020 - 1e-12 and delays.max() <= 0.080 + 1e-12
    assert delays.min() < 0.0205 and delays.max() > 0.0795  # uniform: reaches both ends
    assert abs(delays.mean() - 0.050) < 0.001
    assert abs(delays.std() - 0.030 / np.sqrt(3)) < 0.001  # std of U(-j, j) is j / sqrt(3)


def test_jitter_alone_never_reorders_dense_traffic():
    arrivals = [i * 0.001 for i in range(5000)]  # 1 ms apart, jitter ±30 ms
    model, out = simulate(ImpairmentConfig(delay_s=0.05, jitter_s=0.03), arrivals)
    assert [i for _, i in out] == list(range(5000))
    assert all(t >= arrivals[i] + 0.02 - 1e-12 for t, i in out)
    assert model.counters.reordered == 0


def test_duplicates_come_at_the_configured_rate_right_after_their_original():
    n = 20_000
    model, out = simulate(ImpairmentConfig(duplicate=0.05), [i * 0.001 for i in range(n)])
    dup = model.counters.duplicated
    assert abs(dup / n - 0.05) < 0.006
    indices = [i for _, i in out]
    assert len(indices) == n + dup
    repeats = sum(1 for a, b in itertools.pairwise(indices) if a == b)
    assert repeats == dup  # every copy is adjacent to its original
    assert sorted(set(indices)) == list(range(n))


def test_reorder_makes_the_configured_share_overtake_datagrams_in_flight():
    n = 20_000
    arrivals = [i * 0.005 for i in range(n)]  # 5 ms apart, 50 ms delay: ~10 in flight
    model, out = simulate(ImpairmentConfig(delay_s=0.05, reorder=0.05), arrivals)
    indices = [i for _, i in out]
    assert sorted(indices) == list(range(n))  # nothing lost, nothing duplicated
    overtakers = sum(1 for k, i in enumerate(indices[1:], 1) if i < indices[k - 1])
    assert overtakers > 0.9 * 0.05 * n  # order really is broken that often
    # `reordered` counts datagrams that arrive late because one overtook them
    assert model.counters.reordered > 0.04 * n
    assert sum(1 for t, i in out if t == arrivals[i]) == pytest.approx(0.05 * n, rel=0.12)


def test_all_impairments_together_keep_the_books_balanced():
    n = 10_000
    cfg = ImpairmentConfig(loss=0.3, delay_s=0.05, jitter_s=0.03, duplicate=0.05, reorder=0.05)
    model, out = simulate(cfg, [i * 0.002 for i in range(n)])
    c = model.counters
    assert c.received == n
    assert c.forwarded + c.dropped == n
    assert len(out) == c.forwarded + c.duplicated
    assert abs(c.dropped / n - 0.3) < 0.02
    assert abs(c.duplicated / c.forwarded - 0.05) < 0.01


def test_the_same_seed_replays_the_same_impairment_and_another_seed_does_not():
    cfg = ImpairmentConfig(loss=0.3, delay_s=0.05, jitter_s=0.03, duplicate=0.05, reorder=0.05)
    arrivals = [i * 0.002 for i in range(2000)]
    _, a = simulate(cfg, arrivals, seed=3)
    _, b = simulate(cfg, arrivals, seed=3)
    _, c = simulate(cfg, arrivals, seed=4)
    assert a == b
    assert a != c


@pytest.mark.parametrize(
    "kwargs",
    [{"loss": 1.5}, {"loss": -0.1}, {"duplicate": float("nan")}, {"delay_s": -1.0},
     {"jitter_s": float("inf")}],
)  # fmt: skip
def test_bad_impairment_values_are_refused_with_a_clear_error(kwargs):
    with pytest.raises(ValueError, match="must be"):
        ImpairmentConfig(**kwargs)


def test_durations_parse_with_units_and_bare_numbers_are_milliseconds():
    assert parse_duration_s("50ms") == pytest.approx(0.05)
    assert parse_duration_s("0.25s") == pytest.approx(0.25)
    assert parse_duration_s("500us") == pytest.approx(0.0005)
    assert parse_duration_s("30") == pytest.approx(0.03)
    for bad in ("", "ms", "-5ms", "5 min", "1e3ms"):
        with pytest.raises(ValueError, match="duration"):
            parse_duration_s(bad)


def test_endpoints_parse_and_bad_ones_are_refused():
    assert Endpoint.parse("udpin:127.0.0.1:14560") == Endpoint("udpin", "127.0.0.1", 14560)
    assert Endpoint.parse("udpout:localhost:14550") == Endpoint("udpout", "localhost", 14550)
    for bad in ("tcp:127.0.0.1:5760", "udpin:127.0.0.1", "udpin:127.0.0.1:70000",
                "udpout:127.0.0.1:0"):  # fmt: skip
        with pytest.raises(ValueError, match="endpoint"):
            Endpoint.parse(bad)


@pytest.mark.parametrize(
    "argv",
    [
        ["--loss", "2"],
        ["--delay", "fast"],
        ["--seed", "x"],
        ["--seed=-1"],
        ["--jitter", "-3ms"],
        ["--loss", "nan"],
    ],
)
def test_bad_command_line_exits_2_with_one_line(argv, capsys):
    with pytest.raises(SystemExit) as e:
        main(["relay", *argv, "udpin:127.0.0.1:0", "udpin:127.0.0.1:0"])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("gcs relay: error:")


def test_relay_forwards_both_ways_over_loopback_sockets():
    relay = Relay(Endpoint("udpin", "127.0.0.1", 0), Endpoint("udpin", "127.0.0.1", 0),
                  ImpairmentConfig(), ImpairmentConfig(), seed=1)  # fmt: skip
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    fcu = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for s in (gcs, fcu):
        s.bind(("127.0.0.1", 0))
        s.settimeout(5.0)
    thread = threading.Thread(target=relay.run, daemon=True)
    thread.start()
    try:
        # the vehicle side has no peer until the vehicle spoke: the GCS's first datagram is lost
        gcs.sendto(b"hello vehicle", relay.gcs_address)
        deadline = time.monotonic() + 5.0
        while relay.uplink.counters.undeliverable == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        fcu.sendto(b"heartbeat", relay.vehicle_address)
        assert gcs.recvfrom(100)[0] == b"heartbeat"
        fcu.sendto(b"attitude", relay.vehicle_address)
        assert gcs.recvfrom(100)[0] == b"attitude"
        gcs.sendto(b"param request", relay.gcs_address)
        data, src = fcu.recvfrom(100)
        assert data == b"param request" and src == relay.vehicle_address
    finally:
        relay.stop()
        thread.join(5.0)
        relay.close()
        gcs.close()
        fcu.close()
    assert relay.uplink.counters.forwarded == 2  # one of them undeliverable
    assert relay.uplink.counters.undeliverable == 1
    assert relay.downlink.counters.forwarded == 2
    assert "gcs->vehicle" in relay.summary() and "undeliverable" in relay.summary()
