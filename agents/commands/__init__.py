"""The ``coopnav`` sub-commands of the scheduling layer (``evaluate``, ``train``): declared
as ``coopnav.commands`` entry points in ``pyproject.toml``, so that the CLI of
:mod:`coopnav_env` finds them without importing ``agents``."""
