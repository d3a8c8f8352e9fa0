"""cabledamp: model, check and code-generate active cable damping (Neusser et al. 2022)."""

__version__ = "0.1.0"
