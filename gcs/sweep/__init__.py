"""gcs.sweep: batch headless flights over parameter grids or Monte-Carlo samples.

`load_spec(path) -> SweepSpec`, `SweepSpec.runs() -> list[RunSpec]`, `run_flight(RunSpec) ->
RunResult` (pure: same run, same metrics, bit for bit), `run_sweep(spec, workers=, ray=) ->
list[RunResult]` (local processes or Ray tasks), `write_table`, `write_plots`; the CLI is
`gcs sweep SPEC.toml --out DIR`. `flight` is the one module that composes the sim and fcu cores
in-process (the documented exception to the package boundaries, see its docstring).
"""

from gcs.sweep.spec import FlightSpec, RunSpec, SpecError, SweepSpec, load_spec, parse_spec

__all__ = ["FlightSpec", "RunSpec", "SpecError", "SweepSpec", "load_spec", "parse_spec"]
