"""``coopnav evaluate`` and ``coopnav train``: ``coopnav.commands`` entry points (see
``pyproject.toml``), so that the CLI of :mod:`coopnav_env` finds them without importing agents."""
