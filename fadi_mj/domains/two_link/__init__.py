"""Two-link arm in a vertical plane, each joint driven by its own geared brush DC motor.

The multi-input example of issue 14: six states in two chains, x = (q1, w1, i1, q2, w2, i2),
inputs the two terminal voltages. :mod:`.model` holds the physical parameters, the coupled
model's kernels and a decentralized nominal model; :mod:`.mujoco_plant` steps
``models/two_link_arm.xml`` with the motors' electrical ODEs in Python, and
:mod:`.mujoco_loop` the same step as templates of the compiled loop. Not a registered domain
yet.
"""
