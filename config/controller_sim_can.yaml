# Added to the simulation files by `wheelchair-bringup sim-can` (the paper's scenario through
# the real CAN bridge and simulated drives).
#
# Through a bus, each acceleration command is integrated by the bridge for as long as it is
# current, which DDS and SYNC timing make a few milliseconds more or less than the controller's
# period.  With the paper's simulation value theta_2(0) = 0 ITC has no velocity feedback at
# first, so every such error stays in the velocity until slow adaptation removes it: MSEs
# 2.5-4x those of sim_platform.  theta(0) = (1, lambda) gives the feedback from the first step,
# as the chair files do (the paper's section 3.4 item 4 allows any theta(0)).
controller:
  ros__parameters:
    itc:
      theta_init: [1.0, 1.0, 1.0, 1.0]
