"""A Co-Simulation FMU (FMI 2.0) instantiated with FMPy, its Real variables by name: what a
master loop of exported FMUs (software in the loop) steps."""

from __future__ import annotations

from pathlib import Path


class FmuInstance:
    """A Co-Simulation FMU instance (an .fmu file, or an unzipped one's folder), initialized
    with the ``start`` values, its variables by name."""

    def __init__(self, fmu: str | Path, work: Path, start: dict[str, float] | None = None):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        md = read_model_description(str(fmu))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.fmu = FMU2Slave(
            guid=md.guid,
            unzipDirectory=str(fmu) if Path(fmu).is_dir() else extract(str(fmu), str(work)),
            modelIdentifier=md.coSimulation.modelIdentifier,
            instanceName=md.coSimulation.modelIdentifier,
        )
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        if start:
            self.set(start)
        self.fmu.exitInitializationMode()

    def set(self, values: dict[str, float]) -> None:
        """Set Real variables."""
        self.fmu.setReal([self.vr[k] for k in values], list(values.values()))

    def get(self, *names: str) -> list[float]:
        """Read Real variables."""
        return list(self.fmu.getReal([self.vr[k] for k in names]))

    def close(self) -> None:
        """Terminate and free the instance."""
        self.fmu.terminate()
        self.fmu.freeInstance()
