"""piezoctl_core: the shared leaf of piezoctl.

Both the host (``piezoctl``) and the emulator (``piezoctl_emulator``) depend on this
package; it imports neither.

* :mod:`.protocol` — the wire protocol definition and its codecs (framing, messages,
  classic CAN).
* :mod:`.config` — TOML loading and validation, preset lookup, the one
  :func:`~piezoctl_core.config.config_dir` rule.
* :mod:`.experiment` — the experiment description (``config/experiments/*.toml``).
* :mod:`.plant` — the plant parameters of eq. (8) and their validation rules.
"""

__version__ = "0.1.0"
