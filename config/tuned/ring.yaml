# Tuned TSK set of the ring finger (Eq. 11 by Monte Carlo; robust PI, CEM, CMA-ES).
# data: model hbs2_hand.yaml (/hand/muscle_sim, A_D = 0.963927, B_D = 0.000846946); paper noise 4 mN, disturbance 50 mN; seed 1
# cost (Eq. 11, N^2): tuning draw 9.29503e-06 (Table 6: 4.61144e-05); held-out draw 8.2714e-06 (Table 6: 3.59105e-05)
# nominal steps: max settling/bound 1, max overshoot 1.92 mN; Delta family: max settling/nominal 2
# reproduce: tune --finger ring --config config/hbs2_hand.yaml --seed 1 --budget-s 100 --trajectories 24
/**/ring/force_controller:
  ros__parameters:
    finger: ring
    controller: tsk
    anti_windup: conditional
    tracking_time_s: 4.64537
    tsk:
      v_max_v: 6
      m_nb_n: -0.0386735
      sigma_nb_n: 0.00172629
      sigma_s_n: 0.0872372
      m_pb_n: 0.119916
      sigma_pb_n: 0.0086116
      kp: 1309.42
      ki: 994.137
