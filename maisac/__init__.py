"""maisac: movable-antenna ISAC in low-altitude multi-UAV networks, a reference implementation.

Implements the system model of "Movable Antenna-Enabled Integrated Sensing and Communication in
Low-Altitude UAV Networks" (Li, Rao, Zhang, Wang), as stated in ``docs/model.md``: every equation,
every default, Reading and departure. Docstrings cite its sections as "model.md §N".

Letters used in every shape, fixed once here and never reused:

- ``N``: UAVs
- ``K``: ground entities (communication users ``K_c`` or sensing targets ``K_s``)
- ``M``: antennas per UAV
- ``...``: any leading batch axes (environments, samples)

Units inside the code are SI: metres, seconds, watts, bit/s. dBm and dB appear only in config
field names that say so (``p_max_dbm``, ``gamma_thr_db``) and in reports.
"""

from maisac.config import ScenarioConfig
from maisac.env import ENV_ID, MAISACEnv, MAISACVectorEnv  # importing maisac.env registers ENV_ID

__version__ = "0.1.0"
__all__ = ["ENV_ID", "MAISACEnv", "MAISACVectorEnv", "ScenarioConfig", "__version__"]
