# Tuned TSK set of the thumb finger (Eq. 11 by Monte Carlo; robust PI, CEM, CMA-ES).
# data: model hbs2_hand.yaml (/hand/muscle_sim, A_D = 0.963927, B_D = 0.000846946); paper noise 4 mN, disturbance 50 mN; seed 1
# cost (Eq. 11, N^2): tuning draw 8.14415e-06 (Table 6: 3.50934e-05); held-out draw 7.20057e-06 (Table 6: 2.78261e-05)
# nominal steps: max settling/bound 1.14, max overshoot 0.701 mN; Delta family: max settling/nominal 1.67
# reproduce: tune --finger thumb --config config/hbs2_hand.yaml --seed 1 --budget-s 100 --trajectories 24
/**/thumb/force_controller:
  ros__parameters:
    finger: thumb
    controller: tsk
    anti_windup: conditional
    tracking_time_s: 1.51843
    tsk:
      v_max_v: 4.5
      m_nb_n: -0.0592364
      sigma_nb_n: 0.00360226
      sigma_s_n: 0.0248981
      m_pb_n: 0.215349
      sigma_pb_n: 0.00284012
      kp: 1405.07
      ki: 2000
