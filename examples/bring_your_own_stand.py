"""Bring your own stand: records -> identified parameters -> controller design -> C code.

Without ``--out design.toml`` (and ``--params identified.toml`` further on) the C embeds the
default LQG design for the identified stand.

Run it as a script (``python examples/bring_your_own_stand.py --out my_stand``) or paste the
steps into a notebook.  The "measured" records are simulated here for a stand that is not the
paper's (stiffer cables, a heavier rotor on drive 1); with a real stand, pass your own CSV files
in the record format (``t [s], i1 [A], i2 [A], phi1 [rad], phi2 [rad], x [m], x_n [m]``).

The same steps on the command line:

    cabledamp params > my_stand.toml                      # edit geometry and beam values
    cabledamp identify --params my_stand.toml --data drive1.csv --data drive2.csv \\
        --save-params identified.toml
    cabledamp design --params identified.toml --poles 30,35,40 --zeta 0.5 --out design.toml
    cabledamp export-linear --params design.toml --model closed-loop --out loop.mat
    cabledamp generate --params design.toml --out generated_my_stand
    make -C generated_my_stand O=build check
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from cabledamp import api
from cabledamp.core.records import write_record
from cabledamp.derivation.parameters import to_toml

# the stand "as it is" (unknown to the tool) and what its experimenter writes into the file
TRUE_STAND = {"k_L": 2.0e4, "b_L": 110.0, "I_1": 9.5e-4}


def main(out: Path, duration: float = 20.0, build: bool = False) -> dict[str, object]:
    """Every step, writing into ``out``; returns the numbers the steps printed."""
    from cabledamp.numerics.experiments import sweep_experiment

    out.mkdir(parents=True, exist_ok=True)
    known = api.load_params()  # geometry and beam as measured; k_L, b_L, drives: a guess
    true = api.load_params(**TRUE_STAND)

    # 1. records: one sweep per drive (here simulated; on a real stand, measured)
    records = []
    for drive in (1, 2):
        path = out / f"drive{drive}.csv"
        write_record(path, sweep_experiment(true, drive, duration, seed=drive))
        records.append(path)

    # 2. identify the cables and drives (Secs. 2.1.2-2.1.3)
    result = api.identify(records, known)
    identified = api.identified_params(known, result)
    (out / "identified.toml").write_text(to_toml(identified, "identified from drive1/2.csv"))
    print("identified:", {k: f"{result.parameters[k]:.4g}" for k in TRUE_STAND})

    # 3. the modes of the identified stand and a controller design with chosen poles; its
    #    parameter keys (design_f1..3, design_zeta) make the embedded controller use it
    table = api.modes(identified)
    print("torque-mode frequencies [Hz]:", [round(m["f_hz"], 2) for m in table["torque_mode"]])
    des = api.design(identified, f_hz=(30.0, 35.0, 40.0), zeta=0.5)
    print(
        "discrete closed-loop modes:",
        [round(m["f_hz"], 2) for m in des.as_dict()["modes_discrete"]],
    )
    chosen = {**identified, **des.parameter_keys}
    (out / "design.toml").write_text(to_toml(chosen, "identified stand, poles 30/35/40 Hz"))

    # 4. the linear models as python-control objects: the sampled loop's tip compliance
    models = api.linear_models(chosen, which=("torque", "closed-loop"))
    loop = models["closed-loop"]
    poles = np.abs(loop.poles())
    print(f"closed loop: {loop.nstates} states, largest |pole| {poles.max():.4f} (stable < 1)")

    # 5. the C code for the identified stand with that design (and, with a compiler, its tests)
    gen = api.generate(chosen, out / "generated")
    print(f"generated {len(gen.files)} files into {gen.out_dir}")
    if build:
        import subprocess

        subprocess.run(["make", "-s", "-C", str(gen.out_dir), "O=build", "check"], check=True)
    summary = {
        "identified": {k: result.parameters[k] for k in TRUE_STAND},
        "true": TRUE_STAND,
        "max_abs_pole": float(poles.max()),
        "K_d": des.K_d.tolist(),
        "files": len(gen.files),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="my_stand", help="folder for records, files, C code")
    parser.add_argument("--duration", type=float, default=20.0, help="record length, s")
    parser.add_argument("--build", action="store_true", help="compile and test the C (make)")
    args = parser.parse_args()
    main(Path(args.out), args.duration, args.build)
