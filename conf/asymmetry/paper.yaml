# Only the asymmetries the paper itself names (section 2.3.2, eqs. 7 and 10): direction-
# dependent steering lag and gain, and unequal rear slip stiffness Cs_left != Cs_right. The
# paper gives no magnitudes; these are docs/model.md's (tau 0.01/0.1 s, gain 1/0.8, Cs 1/0.8).
steer_time_constant_left: 0.01
steer_time_constant_right: 0.1
steer_gain_left: 1.0
steer_gain_right: 0.8
steer_dead_time: 0.0
steer_misalignment_deg: 0.0
drive_torque_left: 1.0
drive_torque_right: 1.0
rear_stiffness_left: 1.0
rear_stiffness_right: 0.8
