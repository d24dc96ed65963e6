"""Sweep throughput: flights per minute with 1 and 2 local workers (and 2 Ray CPUs), same sweep.

Scaling over cores is a wall-clock question, so the headline figures are wall-clock, measured
interleaved (1, 2, 1, 2, ...) and the best of REPEATS kept: the machine is shared, the minimum
is the least disturbed figure. Because wall clock on a shared machine mostly measures the other
users, the CPU seconds per flight are printed too — in this process for the serial backend, in
the worker processes (RUSAGE_CHILDREN: the forked workers are our children) for 2 workers —
which show whether parallel runs cost extra CPU; and the ideal 2-core rate they imply. The load
average says how much of the 2 cores the sweep actually had.
"""

import os
import resource
import time

import pytest

from gcs.sweep.runner import run_sweep
from gcs.sweep.spec import parse_spec

pytestmark = [pytest.mark.bench, pytest.mark.filterwarnings("ignore:airframe")]
REPEATS = 2
SPEC = """
[sweep]
seeds = 8
[flight]
script = "step"
alt_m = 3.0
step_ned_m = [1.0, 0.0, 0.0]
duration_s = 8.0
[grid]
wind_n_m_s = [0.0, 5.0]
"""


def _children_cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _time(spec, **kw) -> tuple[float, float, list]:
    """(wall s, CPU s of this process + its finished children, results) of one sweep."""
    c0, k0, t0 = time.process_time(), _children_cpu_s(), time.perf_counter()
    results = run_sweep(spec, **kw)
    wall = time.perf_counter() - t0
    return wall, time.process_time() - c0 + _children_cpu_s() - k0, results


def test_flights_per_minute_with_1_and_2_workers():
    spec = parse_spec(SPEC)
    n = len(spec.runs())
    run_sweep(spec.runs()[:1], workers=1)  # warm caches (numba, airframe) outside the timing
    best = {1: float("inf"), 2: float("inf")}
    cpu = {1: float("inf"), 2: float("inf")}
    reference = None
    for _ in range(REPEATS):
        for workers in (1, 2):
            wall, cpu_s, results = _time(spec, workers=workers)
            best[workers] = min(best[workers], wall)
            cpu[workers] = min(cpu[workers], cpu_s)
            metrics = [repr(r.metrics) for r in results]
            assert reference is None or metrics == reference  # same flights on every backend
            reference = metrics
    fpm = {w: n / best[w] * 60.0 for w in best}
    load = os.getloadavg()
    print(
        f"\nsweep of {n} flights x 8 s sim (+ ~2 s estimator warm-up each), load avg "
        f"{load[0]:.1f} on {os.cpu_count()} CPUs"
    )
    for w in (1, 2):
        print(
            f"  {w} worker{'s' if w > 1 else ' '}: {fpm[w]:6.1f} flights/min (best wall "
            f"{best[w]:.2f} s); {cpu[w] / n:.3f} CPU s per flight"
        )
    print(f"  scaling 2 vs 1 workers (wall): x{fpm[2] / fpm[1]:.2f}")
    print(
        f"  CPU per flight, 2 workers vs serial: x{cpu[2] / cpu[1]:.2f}; on 2 free cores that is "
        f"{2 * 60.0 * n / cpu[2]:.0f} flights/min"
    )
    assert fpm[1] > 0 and fpm[2] > 0


def test_ray_flights_per_minute_with_2_cpus():
    import ray

    spec = parse_spec(SPEC)
    n = len(spec.runs())
    t0 = time.perf_counter()
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    init_s = time.perf_counter() - t0
    best = {"serial": float("inf"), "ray": float("inf")}
    try:
        run_sweep(spec.runs()[:2], ray="local")  # start and warm the 2 Ray workers
        for _ in range(REPEATS):  # interleaved with the serial backend, same conditions
            best["serial"] = min(best["serial"], _time(spec, workers=1)[0])
            best["ray"] = min(best["ray"], _time(spec, ray="local")[0])
    finally:
        ray.shutdown()
    fpm = {k: n / v * 60.0 for k, v in best.items()}
    print(
        f"\nRay, 2 CPUs: {fpm['ray']:6.1f} flights/min (best wall {best['ray']:.2f} s; "
        f"ray.init took {init_s:.1f} s); serial in the same run {fpm['serial']:6.1f}: "
        f"x{fpm['ray'] / fpm['serial']:.2f}; load avg {os.getloadavg()[0]:.1f}"
    )
