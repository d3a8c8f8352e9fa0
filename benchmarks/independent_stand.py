"""The independent stand simulator as a script: `cabledamp.diagnosis.independent_stand`.

Run:
  .venv/bin/python benchmarks/independent_stand.py
"""

from cabledamp.diagnosis.independent_stand import main

if __name__ == "__main__":
    main()
