"""Rigs: several markers on the links of a machine, the hinges between the links, and what
follows from them - relative poses, joint angles, the tip position, mount calibration.

Modules: :mod:`.transforms` (rigid transforms, hinges), :mod:`.model` (the rig and its
kinematics), :mod:`.rigfile` (the TOML rig file), :mod:`.truth` (true joint angles of a
session), :mod:`.relative` (relative pose of two markers with its covariance), :mod:`.chain`
(the kinematic fit of one frame: joint angles with sigmas), :mod:`.frame` (one image to a
:class:`~workbench.rig.frame.RigFrame`) and :mod:`.calibrate` (mount calibration over a
session). See docs/rig.md.
"""
