site_name: cabledamp
site_description: Model, check and code-generate active cable damping (Neusser et al. 2022)
docs_dir: docs
nav:
  - Home: index.md
  - Inputs and the command line: inputs.md
  - Paper checks: paper-checks.md
  - Controllers: control.md
  - Generated C: generated-c.md
  - On the target (firmware, PLC): embedded.md
  - Identification: identification.md
  - Diagnose: diagnose.md
  - Diagnose a closed-loop test: diagnose-closed-loop.md
  - Robustness: robustness.md
  - Commissioning a stand: commission.md
  - The stand's sensors: sensors.md
  - Sensor faults and start-up: faults.md
  - FMU export: fmu.md
  - Python API and examples: python-api.md
  - Layout: layout.md
  - Architecture: architecture.md
  - Design notes: design-notes.md
markdown_extensions:
  - tables
  - toc:
      permalink: true
