# A steady-state Kalman filter on the nominal one-period model (the disturbance observer's),
# its prediction including the observer's residual estimate when the observer is on; gains
# from the sensors group's noise and this process noise (core/estimation.py,
# docs/controller.md "State estimation"). The law, integral action, the observer and the
# residual network read its estimate instead of the raw measurement.
kind: kalman
# process noise: what the nominal model does not know, as an unmodelled rate of change of
# each state, white over a period (Q = (std * sim.dt)^2)
position_process_std: 0.2      # [m/s] of the CG (slip, misalignment, asymmetric drive)
heading_process_std: 0.5       # [rad/s] yaw rate
speed_process_std: 0.1         # [m/s^2] acceleration
steer_process_std: 0.3         # [rad/s] steering rate (servo asymmetry, dead time)
steer_rate_process_std: 100.0  # [rad/s^2] servo acceleration
