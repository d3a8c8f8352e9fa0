"""jinja2 templates shipped with the package (rendered by cabledamp.codegen)."""
