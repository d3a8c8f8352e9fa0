"""The Python interface of cabledamp: what the console commands do, as functions.

    >>> from cabledamp import api
    >>> params = api.load_params(k_L=2.0e4)            # bundled paper values, one key changed
    >>> models = api.linear_models(params)             # python-control StateSpace objects
    >>> models["torque"].input_labels
    ['i1', 'i2', 'x', 'xd', 'w']

Parameter sets are plain ``dict[str, float]`` keyed by the paper's symbols (SI units; see
``cabledamp params``).  Equation numbers refer to Neusser et al. (2022).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from cabledamp.codegen.sources import Options
from cabledamp.control.linear_models import MODELS
from cabledamp.core.params import Params

__all__ = [
    "build_model",
    "commission",
    "design",
    "diagnose",
    "diagnose_closed_loop",
    "export_fmu",
    "generate",
    "identified_params",
    "identify",
    "linear_models",
    "load_params",
    "modes",
    "robustness",
    "simulate",
    "to_statespace",
    "write_diagnosis",
]


def load_params(path: str | Path | None = None, **overrides: float) -> Params:
    """A checked parameter set: the file ``path`` (default: the bundled paper values) with
    ``overrides`` applied, as ``--params P --set KEY=VALUE`` do (raises ``InputError``)."""
    from cabledamp.derivation.parameters import load_params as _load

    return _load(path, overrides)


def build_model(params: Params | None = None) -> Any:
    """The model value of Eqs. (1)-(6) with the named effects whose keys ``params`` holds
    (`cabledamp.derivation.model.Model`: ``.rhs()`` is xdot = f(x, u, d, p) in sympy)."""
    from cabledamp.derivation.effects import build_model as _build

    return _build(params)


def modes(params: Params | None = None) -> dict[str, Any]:
    """Eigenfrequencies and damping ratios: beam alone (28), position mode (31), torque mode
    (35), as ``cabledamp modes --json`` writes them."""
    from cabledamp.derivation.modes import modal_table

    return modal_table(load_params() if params is None else params)


def to_statespace(lin: Any) -> Any:
    """A `cabledamp.control.linear_models.Linear` as a python-control ``StateSpace``."""
    import control

    return control.ss(
        lin.A,
        lin.B,
        lin.C,
        lin.D,
        lin.dt if lin.dt else 0,
        states=list(lin.states),
        inputs=list(lin.inputs),
        outputs=list(lin.outputs),
        name=lin.name.replace("-", "_"),
    )


def linear_models(params: Params | None = None, which: Sequence[str] = MODELS) -> dict[str, Any]:
    """The linear models as python-control ``StateSpace`` objects with named signals.

    ``position`` (Eq. (31); inputs phi1, phi2, x, w; output x_n), ``torque`` (Eq. (35); inputs
    i1, i2, x, xd, w; outputs x_n, phi1, phi2), ``controller`` (the embedded discrete
    controller about its running state ``s_op``, dt = Ts; inputs x_n, phi1, phi2, x;
    outputs i1, i2; states named as the design's ``s_names``) and ``closed-loop``
    (plant, ``n_delay`` samples of I/O delay and controller; input w; outputs x_n, i1, i2;
    dt = Ts).  Deviations from the preloaded operating point, SI units;
    the same matrices ``cabledamp export-linear`` writes.
    """
    from cabledamp.control.linear_models import linear_systems

    params = load_params() if params is None else params
    return {k: to_statespace(v) for k, v in linear_systems(params, tuple(which)).items()}


def design(
    params: Params | None = None,
    f_hz: Sequence[float] | None = None,
    zeta: float | None = None,
    base: str = "experiment",
) -> Any:
    """The torque-mode state feedback placed at ``f_hz`` (three frequencies, Hz) with damping
    ratio ``zeta`` (defaults: the design ``base``, Sec. 4's experiment or Sec. 3.2's
    K_place2), and the embedded controller's feedback for it at the sample time Ts with the
    I/O delay compensated, as ``cabledamp design``.

    Returns an ``EmbeddedDesign``: ``.continuous.K``, ``.K_d`` (on the plant states and the
    commands on their way, ``.gain_states``), ``.poles_z``, ``.current_demand``,
    ``.parameter_keys`` (design_f1..3, design_zeta: add them to a parameter set and
    `generate` embeds this design instead of the default LQG one) and ``.as_dict()``.
    """
    from cabledamp.control.pole_design import embedded_design

    params = load_params() if params is None else params
    return embedded_design(params, None if f_hz is None else tuple(f_hz), zeta, base)


def simulate(
    params: Params,
    t: Any,
    u: Any,
    d: Any | None = None,
    x0: Any | None = None,
) -> Any:
    """The nonlinear model (Eqs. (1)-(6), effects included) on the time grid ``t`` with
    currents ``u`` (N x 2) and disturbances ``d`` = [x, xd, w] (N x 3, default zero).

    Returns a ``Trajectory``: ``.t``, ``.states`` and ``traj["x_n"]`` and the like.
    """
    from cabledamp.numerics.simulate import simulate as _simulate

    return _simulate(params, t, u, d=d, x0=x0)


def identify(records: Sequence[str | Path], params: Params | None = None) -> Any:
    """Cable and drive parameters (Secs. 2.1.2-2.1.3) from records in the record format, the
    geometry and the beam taken from ``params``; as ``cabledamp identify``.

    Returns the identification result: ``.parameters`` (k_L, b_L, I_i, b_Mi, k_ti) and
    ``.std_errors``.
    """
    from cabledamp.core.records import read_record
    from cabledamp.identification.cable_drive import identify as _identify

    params = load_params() if params is None else params
    return _identify([read_record(r) for r in records], params)


def identified_params(params: Params, result: Any) -> Params:
    """``params`` with the identified cable and drive values of ``result`` put in."""
    from cabledamp.identification.cable_drive import identified_params as _ip

    return _ip(params, result)


def generate(
    params: Params | None = None,
    out: str | Path = "generated",
    substeps: int = Options.substeps,
    force: bool = False,
) -> Any:
    """The generated C folder for ``params`` (``cabledamp generate --out out``); a no-op when
    it is up to date.  Returns the result: ``.out_dir``, ``.files``, ``.content_hash``."""
    from cabledamp.codegen.generate import generate as _generate

    params = load_params() if params is None else params
    return _generate(params, Path(out), Options(substeps=substeps), force=force)


def _columns(record: str | Path | dict[str, Any]) -> tuple[dict[str, Any], str]:
    """A record's columns and its name: a file in the record format, or the columns."""
    if isinstance(record, dict):
        return record, "<record>"
    from cabledamp.core.records import read_record

    return read_record(record).columns, str(record)


def diagnose(
    record: str | Path | dict[str, Any],
    params: Params | None = None,
    n_blocks: int = 8,
    workers: int | None = None,
    progress: Callable[[str], None] | None = None,
) -> Any:
    """The discrepancy workflow on an open-loop record (a file in the record format, or its
    columns), the geometry and the beam from ``params``; as ``cabledamp diagnose --data``.

    Returns a `cabledamp.diagnosis.result.Diagnosis`: ``.missing_effects``, ``.gap_before``,
    ``.gap_after``, ``.parameters`` (the extended set), ``.rounds_summary()``, ``.as_json()``
    (what ``--json`` writes, less the run time and the files written)."""
    from cabledamp.diagnosis.common import quiet
    from cabledamp.diagnosis.workflow import diagnose as _diagnose

    columns, source = _columns(record)
    params = load_params() if params is None else params
    return _diagnose(columns, params, source, progress or quiet, n_blocks, workers)


def diagnose_closed_loop(
    record: str | Path | dict[str, Any],
    controller: str | Path,
    params: Params | None = None,
    redesign: bool = False,
    n_blocks: int = 8,
    workers: int | None = None,
    progress: Callable[[str], None] | None = None,
) -> Any:
    """The discrepancy workflow on a closed-loop record (Sec. 4) taken with the controller of
    the generated folder ``controller`` running; the model is ``params`` (default: the
    folder's own parameter set); as ``cabledamp diagnose --controller``.

    Returns a `cabledamp.diagnosis.loop_workflow.LoopDiagnosis` with the shared fields of
    `diagnose`'s result and ``.damping`` (|x_n/w| of the record and the models; with
    ``redesign``, also of a controller designed for the corrected model).  The folder's
    notes (a folder this version does not generate from its parameter set) are in
    ``.notes`` of `cabledamp.reports.controller_folder.load_controller_folder`."""
    from cabledamp.diagnosis.common import quiet
    from cabledamp.diagnosis.loop_damping import with_damping
    from cabledamp.diagnosis.loop_workflow import diagnose_closed_loop as _diagnose
    from cabledamp.reports.controller_folder import load_controller_folder

    folder = load_controller_folder(controller)
    columns, source = _columns(record)
    params = dict(folder.params) if params is None else params
    diag = _diagnose(columns, params, folder.ctrl, source, progress or quiet, n_blocks, workers)
    return with_damping(diag, redesign)


def write_diagnosis(
    diag: Any,
    json: str | Path | None = None,
    out_params: str | Path | None = None,
    report: str | Path | None = None,
    generate: str | Path | None = None,
) -> list[str]:
    """The files of a diagnosis (either workflow), as ``diagnose --json --out-params --report
    --generate`` write them; returns the lines the command prints about them."""
    from cabledamp.diagnosis.loop_workflow import LoopDiagnosis
    from cabledamp.reports.diagnose_outputs import Outputs, header, write_outputs

    def text(path: str | Path | None) -> str | None:
        return None if path is None else str(path)

    files = Outputs(text(json), text(out_params), text(report), text(generate))
    head = header(diag, diag.source)
    if isinstance(diag, LoopDiagnosis):
        from cabledamp.reports.loop_diagnosis import write_loop_report

        return write_outputs(
            diag, files, head, lambda out: write_loop_report(diag, list(diag.damping), out)
        )
    from cabledamp.reports.diagnosis import write_report

    return write_outputs(diag, files, head, lambda out: write_report(diag, out))


def robustness(
    params: Params | None = None,
    box: Any | None = None,
    draws: int = 0,
    seed: int = 0,
    amplitudes: Sequence[float] | None = None,
) -> Any:
    """Margins of the embedded loop and its behaviour over the uncertainty ``box``
    (`cabledamp.control.robustness.Box`, default: the bundled one) on the nonlinear model,
    its corners and ``draws`` random draws; as ``cabledamp robustness``.  Returns the run
    (``.margins``, ``.outcomes``, ``.summary()``)."""
    from cabledamp.control import robustness as rb
    from cabledamp.control.embedded import design_embedded_controller

    params = load_params() if params is None else params
    ctrl = design_embedded_controller(params)
    amps = rb.SINE_AMPLITUDES if amplitudes is None else tuple(amplitudes)
    return rb.run_box(ctrl, params, box or rb.Box(), draws, seed, None, amps)


def export_fmu(
    params: Params | None = None,
    out: str | Path | None = None,
    closed_loop: bool = False,
    controller: bool = False,
) -> Any:
    """An FMI 2.0 FMU of the plant, of plant and controller (``closed_loop``) or of the
    controller alone (``controller``), as ``cabledamp export-fmu`` (default ``out``: its
    model identifier ``.fmu``).  Returns the result (``.path``, ``.guid``, ``.variables``,
    ``.notes``)."""
    from cabledamp.codegen.fmu import CLOSED_LOOP_ID, CONTROLLER_ID, PLANT_ID
    from cabledamp.codegen.fmu import export_fmu as _export

    params = load_params() if params is None else params
    ident = CONTROLLER_ID if controller else CLOSED_LOOP_ID if closed_loop else PLANT_ID
    path = Path(out) if out is not None else Path(f"{ident}.fmu")
    return _export(params, path, closed_loop=closed_loop, controller=controller)


def commission(
    records: Sequence[str | Path],
    params: Params | None = None,
    out: str | Path = "commission",
    precision: str = "double",
    amplitude_n: float = 2.0,
    sil: bool = True,
    pil: bool = True,
    progress: Callable[[str], None] | None = None,
) -> Any:
    """A new stand from its records to a checked controller folder, as ``cabledamp
    commission``: identify (Secs. 2.1.2-2.1.3), diagnose each record, the corrected model in
    ``out/parameters.toml``, the embedded controller for it (Sec. 4), ``out/generated/``, the
    predicted |x_n/w| against the beam alone, the plant and controller FMUs in the loop
    (``sil``), the harness on QEMU (``pil``, where the tools are) and ``out/report.md``.

    Returns the `cabledamp.reports.commission.Commissioning` (``.prediction``, ``.verdict``,
    ``.merged``); ``cabledamp.reports.commission_report.result_json`` gives its JSON."""
    from cabledamp.reports.commission import Settings
    from cabledamp.reports.commission import commission as _commission
    from cabledamp.reports.commission_report import write_report

    params = load_params() if params is None else params
    settings = Settings(precision=precision, amplitude_n=amplitude_n, sil=sil, pil=pil)
    folder = Path(out)
    quiet: Callable[[str], None] = lambda _msg: None  # noqa: E731
    result = _commission([str(r) for r in records], params, folder, settings, progress or quiet)
    write_report(result, folder)
    return result
