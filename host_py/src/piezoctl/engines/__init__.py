"""The engines: the rooms that close the loop on an experiment.

:mod:`~piezoctl.engines.sim` (in process: the C batch loop :mod:`~piezoctl.engines.batch`
or the Python reference loop), :mod:`~piezoctl.engines.runner` (the host loop over a
transport; the C real-time loop :mod:`~piezoctl.engines.rtloop`),
:mod:`~piezoctl.engines.remote` (the firmware as the controller),
:mod:`~piezoctl.engines.target` (the firmware's servo, with ``target_link``,
``target_config`` and ``target_faults``) and :mod:`~piezoctl.engines.servo_reference`
(the servo's float32 twin). See docs/architecture.md.
"""
