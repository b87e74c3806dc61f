"""Sub-commands of the ``coopnav`` CLI, one module each (see :mod:`coopnav_env.cli`; the
scheduling layer's are in :mod:`agents.commands`)."""
