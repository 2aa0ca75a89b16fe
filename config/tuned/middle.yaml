# Tuned TSK set of the middle finger (Eq. 11 by Monte Carlo; robust PI, CEM, CMA-ES).
# data: model hbs2_hand.yaml (/hand/muscle_sim, A_D = 0.963927, B_D = 0.000846946); paper noise 4 mN, disturbance 50 mN; seed 1
# cost (Eq. 11, N^2): tuning draw 8.97565e-06 (Table 6: 4.41017e-05); held-out draw 7.82883e-06 (Table 6: 3.43011e-05)
# nominal steps: max settling/bound 1.6, max overshoot 2 mN; Delta family: max settling/nominal 2
# reproduce: tune --finger middle --config config/hbs2_hand.yaml --seed 1 --budget-s 100 --trajectories 24
/**/middle/force_controller:
  ros__parameters:
    finger: middle
    controller: tsk
    anti_windup: conditional
    tracking_time_s: 2.91359
    tsk:
      v_max_v: 5.5
      m_nb_n: -0.235618
      sigma_nb_n: 0.00647615
      sigma_s_n: 0.00442322
      m_pb_n: 0.0229443
      sigma_pb_n: 0.000689101
      kp: 1374.55
      ki: 1044.78
