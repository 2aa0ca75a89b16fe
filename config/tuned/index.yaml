# Tuned TSK set of the index finger (Eq. 11 by Monte Carlo; robust PI, CEM, CMA-ES).
# data: model hbs2_hand.yaml (/hand/muscle_sim, A_D = 0.963927, B_D = 0.000846946); paper noise 4 mN, disturbance 50 mN; seed 1
# cost (Eq. 11, N^2): tuning draw 8.63345e-06 (Table 6: 4.23478e-05); held-out draw 7.5691e-06 (Table 6: 3.35034e-05)
# nominal steps: max settling/bound 1.2, max overshoot 2 mN; Delta family: max settling/nominal 2
# reproduce: tune --finger index --config config/hbs2_hand.yaml --seed 1 --budget-s 100 --trajectories 24
/**/index/force_controller:
  ros__parameters:
    finger: index
    controller: tsk
    anti_windup: conditional
    tracking_time_s: 1.84114
    tsk:
      v_max_v: 5
      m_nb_n: -0.140397
      sigma_nb_n: 0.000546385
      sigma_s_n: 0.00319309
      m_pb_n: 0.0180513
      sigma_pb_n: 0.000972496
      kp: 1263.97
      ki: 1132.56
