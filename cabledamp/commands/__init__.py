"""One module per console command; each exposes ``add_arguments`` and ``run``."""
