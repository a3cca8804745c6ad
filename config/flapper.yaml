# Parameters of the `sim` node (node flapper_sim), one line for each row of the table in
# flapper_ros/core/parameters.py, at its default: the flapper at the paper's optimum b = 1,
# K_g = 1.3 in the loosely packed granular medium (C_S/C_F = 1.82, gamma0 = 13.8 deg).
# C_S and C_F are illustrative magnitudes: only their ratio changes the dimensionless dynamics.
#
#   ros2 run flapper_ros sim --ros-args --params-file \
#     $(ros2 pkg prefix flapper_ros)/share/flapper_ros/config/flapper.yaml
#
# or, after the README's pip install, from the repository's root:
#
#   .venv/bin/flapper sim --ros-args --params-file config/flapper.yaml
#
# Floats keep their decimal point: a parameter's type is fixed when it is declared.
/**:
  ros__parameters:
    medium: granular             # granular | viscous
    amplitude: 0.1               # m, y0 of the driven end; b = y0 / L = 1
    frequency: 1.0               # Hz
    stiffness: 0.26              # N*m/rad, kappa; K_g = kappa / (2 r C_F L^2) = 1.3
    length: 0.1                  # m, rod length L
    radius: 0.005                # m, rod radius r < L
    C_S: 3640.0                  # N/m^2, granular RFT
    C_F: 2000.0                  # N/m^2, granular RFT; C_par = 2 r C_F
    gamma0: 0.24085543677521748  # rad (13.8 deg), granular RFT
    xi_perp: 2.0                 # N*s/m^2, viscous RFT (unused in a granular medium)
    drag_ratio: 2.0              # xi_perp / xi_par, viscous RFT (unused here)
    initial_angle: 0.0           # rad, theta at start and on reset
    waveform: sine               # sine | triangle | tanh (tanh(S sin)/tanh(S))
    waveform_shape: 4.0          # S of the tanh waveform (0: the sine); unused otherwise
    drive_source: waveform       # waveform | command (follow ~/joint_commands)
    links: 1                     # rigid links; N > 1: a chain of N links of L/N
    stiffness_profile: []        # factor of each spring on the uniform one; []: uniform
    time_step: 0.001             # s of simulated time per integration step
    publish_rate: 100.0          # Hz, per second of simulated time
    real_time_factor: 1.0        # simulated s per wall s; 0 runs as fast as possible
    frame_id: flapper_base       # origin at the mean hinge position, x along the rod at rest
    step_count: 1                # integration steps per call of ~/step (while paused)
    publish_clock: true          # false: leave /clock to another source
