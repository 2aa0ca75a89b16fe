# Tuned TSK set of the little finger (Eq. 11 by Monte Carlo; robust PI, CEM, CMA-ES).
# data: model hbs2_hand.yaml (/hand/muscle_sim, A_D = 0.963927, B_D = 0.000846946); paper noise 4 mN, disturbance 50 mN; seed 1
# cost (Eq. 11, N^2): tuning draw 1.2262e-05 (Table 6: 0.000107916); held-out draw 1.05816e-05 (Table 6: 8.26178e-05)
# nominal steps: max settling/bound 1.5, max overshoot 1.49 mN; Delta family: max settling/nominal 2.25
# reproduce: tune --finger little --config config/hbs2_hand.yaml --seed 1 --budget-s 100 --trajectories 24
/**/little/force_controller:
  ros__parameters:
    finger: little
    controller: tsk
    anti_windup: conditional
    tracking_time_s: 0.149457
    tsk:
      v_max_v: 6.5
      m_nb_n: -0.00305455
      sigma_nb_n: 0.00191853
      sigma_s_n: 0.0186662
      m_pb_n: 0.0423225
      sigma_pb_n: 0.00990557
      kp: 854.685
      ki: 482.612
