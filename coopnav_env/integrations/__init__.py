"""Adapters to multi-agent RL libraries (each imports its library only when used).

* :mod:`coopnav_env.integrations.benchmarl`: every suite task as a BenchMARL task
  (``CoopNavTask.SPREAD`` ..., YAML configs in ``conf/task/coopnav/``) on the native
  batched TorchRL env :mod:`coopnav_env.torchrl_env`;
* :mod:`coopnav_env.integrations.rllib`: an RLlib ``MultiAgentEnv`` (policy mapping for
  ``cauv`` and ``fauv``, masks under RLlib's key, the team reward counted once).
"""
