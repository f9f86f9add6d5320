"""Remote steppers: the control step (observer + controller) running on a target.

``firmware:URL[@BAUD]``
    The piezoctl firmware (controller_c/firmware, docs/firmware.md) over pyserial's
    ``serial_for_url``: ``socket://127.0.0.1:PORT`` for QEMU (``make -C
    controller_c/firmware qemu``), ``/dev/ttyACM0`` (default 2.625 Mbaud) for a board.

Per sample ``k`` the host sends ``ControlRequest`` seq ``k mod 2^16`` (tip, charge,
current, reference) and waits for the ``ControlOutput`` of the same seq (u, status,
tick). The firmware runs ``pz_observer_correct -> pz_icsmc_step -> pz_observer_predict``
in float32 in its SysTick ISR. A silent or dead target raises
:class:`piezoctl.link.transport.LinkError` after ``timeout`` seconds, never hangs; so does a
firmware watchdog trip during a run (the target went to 0 V and will reset its state).

:func:`open_remote` opens the link, checks the protocol version (Heartbeat) and the
firmware's rate against the experiment, and uploads the experiment's controller
parameters and the observer design for its Ts (word by word, ``FW_PARAM_*`` ids of
``controller_c/firmware/fw_params.h``), so the target runs exactly the numbers the host
would, whatever the image was built with.
"""

from __future__ import annotations

import math
import struct
import time
from typing import Any

from piezoctl_core.protocol import decode_message, encode_message, load_protocol

from piezoctl.errors import PiezoctlError
from piezoctl.laws.controller import StepOutput
from piezoctl.link.transport import LinkError, SerialTransport

__all__ = ["FW_PARAM_CTRL_COMMIT", "FW_PARAM_CTRL_WORD", "FW_PARAM_OBS_COMMIT",
           "FW_PARAM_OBS_WORD", "FirmwareStepper", "RemoteError", "firmware_params",
           "named_values", "open_remote", "struct_words"]

# controller_c/firmware/fw_params.h
FW_PARAM_CTRL_WORD, FW_PARAM_CTRL_COMMIT = 0x1000, 0x10FF
FW_PARAM_OBS_WORD, FW_PARAM_OBS_COMMIT = 0x1100, 0x11FF
_INT_FIELDS = {"pz_icsmc_params_t": ("use_fhat", "antiwindup"),
               "pz_observer_params_t": ("channel_mask", "use_mrc")}
STATUS_WATCHDOG, STATUS_RESYNC, STATUS_LINK_ERR = 0x1000, 0x2000, 0x4000
NAN = math.nan


class RemoteError(PiezoctlError, ValueError):
    """The target rejected a request (a ParamSet with BAD_PARAM, a bad commit, ...)."""


def firmware_params() -> dict[str, Any]:
    """The firmware's named parameter table (config/protocol/firmware_params.json, generated
    from the C headers by controller_c/firmware/tools/gen_param_ids.py)."""
    import json

    from piezoctl_core.config import config_dir

    return json.loads((config_dir() / "protocol" / "firmware_params.json").read_text())


def _member(cdata: Any, path: str) -> Any:
    """``cdata.mrc.beta[3]`` for the path ``"mrc.beta[3]"``."""
    obj = cdata
    for part in path.split("."):
        name, *idx = part.replace("]", "").split("[")
        obj = getattr(obj, name)
        for i in idx:
            obj = obj[int(i)]
    return obj


def named_values(ctype: str, cdata: Any) -> list[tuple[int, float]]:
    """``[(param id, value)]`` of a float32-build parameter struct, member by member by
    name (the firmware finds each id's member by offsetof): float members as their float32
    value, integer members as the integer.

    Parameters
    ----------
    ctype : str
        The C struct type name (e.g. ``"pz_icsmc_params_t"``).
    cdata : cffi cdata
        A pointer to that struct in the float32 build.
    """
    tab = firmware_params()[ctype]
    return [(f["id"], float(_member(cdata, f["name"]))) for f in tab["fields"]]


def struct_words(ffi: Any, ctype: str, cdata: Any) -> list[float]:
    """A float32-build parameter struct as the firmware's ParamSet words: float words as
    their float32 value, the integer words (see fw_params.h) as the integer.

    Parameters
    ----------
    ffi : cffi.FFI
        The float32 build's ffi.
    ctype : str
        The C struct type name.
    cdata : cffi cdata
        A pointer to that struct.
    """
    raw = bytes(ffi.buffer(cdata))
    n = len(raw) // 4
    ints = {ffi.offsetof(ctype, f) // 4 for f in _INT_FIELDS[ctype]}
    mrc = ffi.offsetof(ctype, "mrc") // 4  # mrc.n_elements is the first member
    ints.add(mrc)
    words = struct.unpack(f"<{n}I", raw)
    floats = struct.unpack(f"<{n}f", raw)
    return [float(words[i]) if i in ints else floats[i] for i in range(n)]


class FirmwareStepper:
    """The firmware as a :class:`piezoctl.engines.host_loop.RemoteStepper` over a serial URL.

    The link is a :class:`piezoctl.link.transport.SerialTransport` (:attr:`link`: opening,
    framing, read/write errors); this class adds the firmware's request/reply services
    and keeps the frames that arrive behind an awaited reply for the next wait.

    Parameters
    ----------
    url, baudrate, connect_timeout
        As for :class:`~piezoctl.link.transport.SerialTransport` (``connect_timeout``: QEMU
        still starting).
    timeout : float
        Seconds to wait for any single answer (ControlOutput, ParamValue, Heartbeat).
    """

    _role = "the firmware"  # in messages
    _scheme = "firmware"  # the link's name is SCHEME:URL
    _config_error: type[Exception] = ValueError  # an experiment it cannot run

    def __init__(self, url: str, baudrate: int = 2_625_000, timeout: float = 5.0,
                 connect_timeout: float = 0.0) -> None:
        self.url = url
        self.name = f"{self._scheme}:{url}"
        self.u_limit = 80.0
        self.timeout = float(timeout)
        self._proto = load_protocol()
        self._pending: list[Any] = []  # frames read after an awaited reply, not yet seen
        self.faults: list[dict[str, Any]] = []
        self.watchdog_reports: list[tuple[int, int]] = []  # (seq, tick) of 0 V reports
        self._seq_hb = self._seq_param = 0
        #: The serial link (:class:`piezoctl.link.transport.SerialTransport`; None once closed).
        self.link: SerialTransport | None = SerialTransport(
            url, baudrate, name=self.name, write_timeout=self.timeout,
            connect_timeout=connect_timeout)
        self._running = False

    @property
    def link_errors(self) -> int:
        """Frames dropped on the link (bad CRC, length, garbage): the decoder's count."""
        return self.link.frames_dropped if self.link is not None else 0

    # ------------------------------------------------------------------ wire
    def _send(self, message: str, values: dict[str, Any], seq: int) -> None:
        if self.link is None:
            raise LinkError(f"{self.name}: link closed")
        self.link.write(encode_message(message, values, seq & 0xFFFF, self._proto))

    def _recv(self, want: str, seq: int | None, what: str) -> dict[str, Any]:
        """Wait for message ``want`` (with ``seq`` if given); other frames go to :meth:`_keep`.

        Frames that arrived after the wanted one in the same read are kept for the next
        call: a read can hold many frames (the firmware streams under load).
        """
        deadline = time.monotonic() + self.timeout
        while True:
            frames = self._pending or self._frames(deadline)
            self._pending = []
            for i, frame in enumerate(frames):
                msg, fields = decode_message(frame, self._proto)
                try:
                    if self._keep(msg.name, fields, frame):
                        continue
                except LinkError:
                    self._pending = list(frames[i + 1:])
                    raise
                if msg.name == want and (seq is None or frame.seq == (seq & 0xFFFF)):
                    self._pending = list(frames[i + 1:])
                    fields["_seq"] = frame.seq
                    return fields
            if time.monotonic() >= deadline:
                raise LinkError(f"{self.name}: no {what} within {self.timeout:g} s "
                                "(target dead or not running the piezoctl firmware?)")

    def _keep(self, msg: str, fields: dict[str, Any], frame: Any) -> bool:
        """Record a Fault or a watchdog report; True if the frame was one.

        Raises
        ------
        LinkError
            A watchdog report while stepping (the firmware is at 0 V).
        """
        if msg == "Fault":
            self.faults.append({"seq": frame.seq, **fields})
            return True
        if msg == "ControlOutput" and fields["status"] & STATUS_WATCHDOG:
            self.watchdog_reports.append((frame.seq, int(fields["tick"])))
            if self._running:
                raise LinkError(f"{self.name}: firmware watchdog tripped after seq "
                                f"{frame.seq} (no request in time); it is at 0 V")
            return True
        return False

    def _frames(self, deadline: float, wait: float = 0.05) -> list[Any]:
        """What has arrived, else what arrives within ``wait`` s (bounded by ``deadline``)."""
        if self.link is None:
            raise LinkError(f"{self.name}: link closed")
        return self.link.read_frames(max(0.0, min(wait, deadline - time.monotonic())))

    # ------------------------------------------------------------------ services
    def heartbeat(self) -> dict[str, Any]:
        """Heartbeat -> the firmware's Heartbeat (uptime, version, state)."""
        self._seq_hb = (self._seq_hb + 1) & 0xFFFF
        self._send("Heartbeat", {"uptime": int(time.monotonic() * 1000) & 0xFFFFFFFF,
                                 "protocol_version": self._proto.version, "state": 2},
                   self._seq_hb)
        hb = self._recv("Heartbeat", None, "Heartbeat")
        if hb["protocol_version"] != self._proto.version:
            raise LinkError(f"{self.name}: protocol version {hb['protocol_version']} != "
                            f"{self._proto.version}")
        return hb

    def _param(self, msg: str, pid: int, value: float | None) -> tuple[float, int]:
        self._seq_param = (self._seq_param + 1) & 0xFFFF
        fields: dict[str, Any] = {"target": self._proto.node_id("firmware"), "param": pid}
        if value is not None:
            fields["value"] = value
        self._send(msg, fields, self._seq_param)
        pv = self._recv("ParamValue", self._seq_param, f"ParamValue for param 0x{pid:04x}")
        return float(pv["value"]), int(pv["result"])

    def get_param(self, pid: int) -> float:
        """ParamGet; the value, RemoteError on a refusal."""
        v, res = self._param("ParamGet", pid, None)
        if res:
            raise RemoteError(f"ParamGet 0x{pid:04x}: result {res}")
        return v

    def set_param(self, pid: int, value: float) -> float:
        """ParamSet; returns the value now in effect, raises RemoteError on a refusal.

        Parameters
        ----------
        pid : int
            Parameter id (``PZ_PARAM_*``).
        value : float
            The value, in the parameter's SI unit.
        """
        v, res = self._param("ParamSet", pid, value)
        if res:
            raise RemoteError(f"ParamSet 0x{pid:04x} = {value!r}: result {res}")
        return v

    def _upload(self, commit: int, values: list[tuple[int, float]]) -> None:
        for pid, w in values:
            got = self.set_param(pid, w)
            if not (got == w or (math.isnan(got) and math.isnan(w))):
                raise RemoteError(f"param 0x{pid:04x}: wrote {w!r}, read back {got!r}")
        self.set_param(commit, 1.0)

    def upload_controller(self, params: Any) -> None:
        """Load an :class:`piezoctl.laws.controller.IcsmcParams` (as its float32 C struct)."""
        from piezoctl.laws.controller import backend

        ffi = backend("f32").ffi
        self._upload(FW_PARAM_CTRL_COMMIT, named_values("pz_icsmc_params_t", params.to_c(ffi)))
        self.u_limit = float(params.u_limit)

    def upload_observer(self, design: Any) -> None:
        """Load an :class:`piezoctl.observer.ObserverDesign` (``to_c``, float32)."""
        from piezoctl.laws.controller import backend

        ffi = backend("f32").ffi
        self._upload(FW_PARAM_OBS_COMMIT, named_values("pz_observer_params_t", design.to_c(ffi)))

    def upload_experiment(self, exp: Any, observer: str) -> Any:
        """Load the controller of ``exp`` (its overrides, float32, at ``exp.Ts``) and the
        observer preset ``observer`` designed for ``exp.Ts``.

        Parameters
        ----------
        exp : piezoctl.setup.Setup or piezoctl_core.experiment.Experiment
            The resolved setup (its law's parameters are uploaded, no second build) or
            an experiment (its controller built here).
        observer : str
            Observer preset name or file.

        Returns
        -------
        piezoctl.laws.controller.IcsmcParams
            The controller's parameters (float64, as loaded).

        Raises
        ------
        ValueError
            (``_config_error``) The experiment's controller is not an ICSMC, the only law
            the firmware runs.
        """
        from piezoctl.laws.controller import load_controller
        from piezoctl.observer import load_observer_design
        from piezoctl.setup import Setup

        if isinstance(exp, Setup):  # the parameters are the same for either build
            ctrl, exp = exp.law, exp.experiment
        else:
            ctrl = load_controller(exp.controller, exp.Ts, "f32", exp.controller_overrides)
        params = getattr(ctrl, "params", None)
        kind = type(params).__name__
        if params is None or kind not in ("IcsmcParams", "IcsmcFfParams"):
            raise self._config_error(f"{self._role} runs the ICSMC; {exp.controller!r} is not one")
        # icsmc_ff: its feedback law here; the servo's feedforward by upload_feedforward
        self.upload_controller(params.feedback() if kind == "IcsmcFfParams" else params)
        self.upload_observer(load_observer_design(observer, exp.Ts))
        return params

    # ------------------------------------------------------------------ RemoteStepper
    def step(self, k: int, tip: float, charge: float, current: float, r: float) -> StepOutput:
        """One ControlRequest for sample ``k`` and its ControlOutput.

        Parameters
        ----------
        k : int
            Sample index.
        tip : float
            Measured tip displacement [m].
        charge : float
            Measured charge [C].
        current : float
            Measured current [A].
        r : float
            Reference [m].
        """
        self._running = True
        self._send("ControlRequest", {"tip_displacement": tip, "charge": charge,
                                      "current": current, "reference": r}, k)
        out = self._recv("ControlOutput", k, f"ControlOutput for sample {k}")
        self.last_tick = int(out["tick"])
        return StepOutput(float(out["u"]), NAN, NAN, NAN, NAN, int(out["status"]))

    def close(self) -> None:
        """Close the link (idempotent)."""
        if self.link is not None:
            self.link.close()
            self.link = None


def open_remote(spec: str, exp: Any, *, observer: str | None = None,
                watchdog_ms: float | None = None, timeout: float = 5.0,
                connect_timeout: float = 0.0, upload: bool = True) -> FirmwareStepper:
    """``firmware:URL[@BAUD]`` -> a connected, configured :class:`FirmwareStepper`.

    Uploads the controller of ``exp`` (with its overrides, at ``exp.Ts``) and the
    observer preset ``observer`` designed for ``exp.Ts``; sets WATCHDOG_MS if given.
    Raises ValueError for a bad spec or an experiment the firmware cannot run, and
    LinkError when the target does not answer.

    Parameters
    ----------
    spec : str
        ``firmware:URL[@BAUD]`` (``socket://127.0.0.1:PORT`` for QEMU, ``/dev/ttyACM0``).
    exp : Setup or Experiment
        The resolved setup (:func:`piezoctl.setup.resolve`) or the experiment whose
        controller (with its overrides) is uploaded.
    observer : str, optional
        Observer preset designed for ``exp.Ts`` and uploaded; None: the setup's (the one
        ``run --observer`` chose), else the experiment's ``observer``, else ``paper_kalman``.
    watchdog_ms : float, optional
        The target's WATCHDOG_MS [ms]; None: left as is.
    timeout : float, optional
        Seconds to wait for any single answer.
    connect_timeout : float, optional
        Seconds to retry the connection (QEMU still starting); 0: once.
    upload : bool, optional
        False: connect only (the target already configured).
    """
    from piezoctl.setup import Setup

    setup, exp = (exp, exp.experiment) if isinstance(exp, Setup) else (None, exp)
    if observer is None:  # the observer the run asked for, not a fixed one
        observer = ((setup.observer_name if setup is not None else None)
                    or getattr(exp, "observer", None) or "paper_kalman")
    kind, _, rest = spec.partition(":")
    if kind != "firmware" or not rest:
        raise ValueError(f"unknown remote {spec!r}: use firmware:URL[@BAUD] "
                         "(e.g. firmware:socket://127.0.0.1:4321, firmware:/dev/ttyACM0)")
    url, _, baud = rest.rpartition("@") if "@" in rest else (rest, "", "")
    fw = FirmwareStepper(url, int(float(baud)) if baud else 2_625_000, timeout=timeout,
                         connect_timeout=connect_timeout)
    try:
        fw.heartbeat()
        rate = fw.get_param(0x0003)  # SAMPLE_RATE
        if abs(rate - exp.rate_hz) > 1e-6 * exp.rate_hz:
            raise ValueError(f"firmware runs at {rate:g} Hz, experiment {exp.name} at "
                             f"{exp.rate_hz:g} Hz: rebuild with RATE_HZ={exp.rate_hz:g}")
        if watchdog_ms is not None:
            fw.set_param(0x0001, float(watchdog_ms))
        if upload:
            fw.upload_experiment(setup or exp, observer)
        else:
            fw.u_limit = fw.get_param(0x0002)  # VOLTAGE_LIMIT
    except RemoteError as exc:
        fw.close()
        raise ValueError(f"firmware refused the configuration: {exc}") from exc
    except BaseException:
        fw.close()
        raise
    return fw
