"""FMI 2.0 export: the plant, or plant and embedded controller, as an FMU (ME and Co-Simulation).

The FMU's C is the CasADi code of the model value (`codegen.emit.emit_c` on the functions of
`numerics.casadi_functions` and `numerics.controller_functions`) plus the wrapper: the FMI 2.0
functions in one C file that is the same for every model (``templates/fmu_fmi2.c``) and a
rendered configuration header for the model (``templates/fmu_config.h.j2``).  The XML is
rendered from ``templates/fmu_*.xml.j2``.  Nothing of the model is retyped: variable lists, value
references, start values, units, the ``ModelStructure`` dependencies (structural Jacobian
sparsity of the CasADi expressions) and the state nominals all come from the model value.

The parts, one module each:

* `codegen.fmu_spec`: the variable table and the functions (`fmu_spec`, `FmuSpec`);
* `codegen.fmu_units`: unit strings as FMI units (`base_units`, `per_second`);
* `codegen.fmu_structure`: the ``ModelStructure`` (`model_structure`);
* `codegen.fmu_package`: rendering, GUID, binary and zip (`fmu_sources`, `export_fmu`);
* `codegen.fmu_controller`: the controller FMU (``export-fmu --controller``): the generated
  controller C alone, Co-Simulation, one controller sample per ``Ts`` (`controller_fmu`).

Model Exchange event indicators: one per ``sign`` and ``Max`` node of ``model.rhs()``
(`cabledamp.derivation.switches.model_switches`; coulomb_friction: phid1, phid2; cable_slack:
the unclipped F_1, F_2), each with a mode held between events: a Max is taut or slack, a sign
slips (+-1) or sticks (0, Filippov's equivalent value -a/b with gdot = a + b sign).  The modes'
ODE and the switching function (g, a, b) are CasADi functions of the same model value
(`cabledamp.numerics.switching.switch_functions`); a model without sign/Max gets neither.
"""

from __future__ import annotations

from cabledamp.codegen.fmu_controller import CONTROLLER_ID, STEP_RTOL, controller_fmu
from cabledamp.codegen.fmu_package import (
    BINARY_DIR,
    CASADI_EXTRA_FLAGS,
    FMI_HEADERS,
    STRICT_FLAGS,
    FmuBuildError,
    FmuExport,
    FmuSources,
    build_binary,
    build_commands,
    content_guid,
    export_fmu,
    fmi_include_dir,
    fmu_sources,
    wrapper_source,
)
from cabledamp.codegen.fmu_spec import (
    CLOSED_LOOP_ID,
    DEFAULT_CS_MAX_STEP,
    PLANT_ID,
    FmuSpec,
    fmu_spec,
)
from cabledamp.codegen.fmu_types import Unknown, Variable
from cabledamp.codegen.fmu_units import base_units, per_second
from cabledamp.derivation.switches import SW_MAX, SW_SIGN, Switch, model_switches
from cabledamp.numerics.switching import switch_functions

__all__ = [
    "BINARY_DIR",
    "CASADI_EXTRA_FLAGS",
    "CLOSED_LOOP_ID",
    "CONTROLLER_ID",
    "DEFAULT_CS_MAX_STEP",
    "FMI_HEADERS",
    "PLANT_ID",
    "STEP_RTOL",
    "STRICT_FLAGS",
    "SW_MAX",
    "SW_SIGN",
    "FmuBuildError",
    "FmuExport",
    "FmuSources",
    "FmuSpec",
    "Switch",
    "Unknown",
    "Variable",
    "base_units",
    "build_binary",
    "build_commands",
    "content_guid",
    "controller_fmu",
    "export_fmu",
    "fmi_include_dir",
    "fmu_sources",
    "fmu_spec",
    "model_switches",
    "per_second",
    "switch_functions",
    "wrapper_source",
]
