"""
The fault campaign (``wheelchair-faults``): the chain, injectors, classes, runner and report.

A node layer (rclpy and the message packages) beside :mod:`wheelchair_control.nodes`.  The
parts, in the order the data flows (each module imports only those above it):

- the **chain**: :mod:`.filters` (the interposer's filters: drop, delay, hold, corrupt,
  reorder, re-stamp, shift, repeat), :mod:`.harness_node` (the interposer node on the
  controller's inputs and output, its tracking-error probe and service clients) and
  :mod:`.chain` (the whole ``sim-can`` chain with the interposer, spun in a thread and
  sampled into a :class:`~wheelchair_control.core.fault_metrics.Trace`; the requests the
  campaign makes of it);
- the **injectors**: :mod:`.injectors` (each fault, started, ended and repaired on a chain;
  the seeded factories that draw one injection's fault);
- the **catalogue of classes**: :mod:`.catalogue` (the fault classes by name: what the chair
  must do, the detection bound it is judged against, its injector; the stop bound and the
  greatest speed from the parameters in force);
- the **runner**: :mod:`.runner` (one chain per class, each injection prepared by requests,
  injected at cruise, observed, released, watched and measured with
  :func:`~wheelchair_control.core.fault_metrics.measure_injection`);
- the **report**: ROS-free, so in its own layers: :mod:`wheelchair_control.core.fault_metrics`
  (the measurement of one injection, a class's summary) and
  :mod:`wheelchair_control.offline.fault_report` (the JSON, the table in RELIABILITY.md, the
  speed plot, the bag checks).

The deployment that ships runs on the same parts: :mod:`.deployment` (the chair's nodes in
their own processes as ``chair.launch.py`` starts them: its chain, injectors and classes),
:mod:`.availability` (the deployed chair driven under a competing load), :mod:`.process` (the
class whose bridge runs in a process of its own) and :mod:`.bus` (the localhost CAN bus
server and the world's priority); :mod:`.children` stops whatever the campaign left running as
it ends.  The front end is :mod:`wheelchair_control.cli.faults`,
which imports this package only inside its functions (the cli layer is ROS-free).
"""
