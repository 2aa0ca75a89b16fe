# The paper's controllers: the five TSK sets of Table 6 (Cont. 1-5), no anti-windup, as in
# sections 4 and 5. A second --params-file over config/hbs2_hand.yaml (the shipped defaults,
# whose law is the MPC):
#   hand --params-file config/hbs2_hand.yaml --ros-args --params-file config/paper_table6.yaml
# `make bench`'s paper tables (Tables 4 and 5, Figs. 7-9) use it. With it a step down
# undershoots (the integral winds while the output is pinned at 0 V, doc/force_controller.md).

/**/force_controller:
  ros__parameters:
    controller: tsk
    anti_windup: none

# thumb: Table 6, Cont. 1.
/**/thumb/force_controller:
  ros__parameters:
    tsk: {v_max_v: 4.5, m_nb_n: -0.1, sigma_nb_n: 0.010, sigma_s_n: 0.017, m_pb_n: 0.020,
          sigma_pb_n: 0.002, kp: 350.0, ki: 60.0}

# index: Table 6, Cont. 2.
/**/index/force_controller:
  ros__parameters:
    tsk: {v_max_v: 5.0, m_nb_n: -0.1, sigma_nb_n: 0.010, sigma_s_n: 0.017, m_pb_n: 0.030,
          sigma_pb_n: 0.002, kp: 360.0, ki: 65.0}

# middle: Table 6, Cont. 3.
/**/middle/force_controller:
  ros__parameters:
    tsk: {v_max_v: 5.5, m_nb_n: -0.1, sigma_nb_n: 0.010, sigma_s_n: 0.020, m_pb_n: 0.037,
          sigma_pb_n: 0.002, kp: 375.0, ki: 75.0}

# ring: Table 6, Cont. 4.
/**/ring/force_controller:
  ros__parameters:
    tsk: {v_max_v: 6.0, m_nb_n: -0.1, sigma_nb_n: 0.010, sigma_s_n: 0.025, m_pb_n: 0.045,
          sigma_pb_n: 0.002, kp: 370.0, ki: 88.0}

# little: Table 6, Cont. 5.
/**/little/force_controller:
  ros__parameters:
    tsk: {v_max_v: 6.5, m_nb_n: -0.1, sigma_nb_n: 0.010, sigma_s_n: 0.040, m_pb_n: 0.100,
          sigma_pb_n: 0.010, kp: 190.0, ki: 80.0}
