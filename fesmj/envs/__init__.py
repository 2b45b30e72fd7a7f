"""Gymnasium environments of the FES-driven knee (the optional extra ``fesmj[rl]``).

``import fesmj.envs`` registers:

- ``fesmj/KneeFES-v0``: :class:`fesmj.envs.knee.KneeFESEnv`, one knee; the action is the
  stimulation (a current per muscle in [-1, 1], optionally the pulse width), one env step one
  stimulation pulse of the chosen device or a documented control period; the observation what
  a sensor gives plus the reference and its preview (:mod:`fesmj.envs.episode`);
- its vector entry point, :class:`fesmj.envs.vector.KneeFESVectorEnv`: N knees stepped on
  MuJoCo's thread pool (``mujoco.batch``), each sub-env equal to the single env bit for bit:
  ``gymnasium.make_vec("fesmj/KneeFES-v0", num_envs=N, vectorization_mode="vector_entry_point")``.

Options (``gymnasium.make(..., **options)``): :class:`fesmj.envs.options.EnvOptions`.

May use: :mod:`fesmj.envs.episode`, :mod:`fesmj.envs.knee`, :mod:`fesmj.envs.vector`,
:mod:`fesmj.errors`, gymnasium.
"""

from __future__ import annotations

try:
  import gymnasium
except ImportError as err:  # pragma: no cover - the extra is missing
  raise ImportError("fesmj.envs needs Gymnasium: pip install 'fesmj[rl]'") from err

from fesmj.envs.options import EnvOptions
from fesmj.envs.knee import KneeFESEnv
from fesmj.envs.vector import KneeFESVectorEnv

__all__ = ["ENV_ID", "EnvOptions", "KneeFESEnv", "KneeFESVectorEnv"]

ENV_ID = "fesmj/KneeFES-v0"

if ENV_ID not in gymnasium.registry:
  gymnasium.register(id=ENV_ID, entry_point="fesmj.envs.knee:KneeFESEnv",
                     vector_entry_point="fesmj.envs.vector:KneeFESVectorEnv",
                     disable_env_checker=False)
