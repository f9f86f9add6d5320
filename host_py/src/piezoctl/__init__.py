"""piezoctl: real-time control of a piezoelectric patch actuator with an RL shunt.

The control law runs in C (``controller_c``) and is called through cffi; this package
loads configurations, runs experiments against the emulator or a bench, and owns the CLI.
"""

__version__ = "0.1.0"
