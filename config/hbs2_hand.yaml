# HBS 2.0 hand: parameters of every node, in rcl --params-file form.
#   ros2 launch tcp_muscle_control hand.launch.py [namespace:=left_hand]
#   ros2 run tcp_muscle_control force_controller --ros-args -r __ns:=/hand/index \
#       --params-file config/hbs2_hand.yaml
# Units are SI: N, V, V^2, s. Sections apply in file order; later ones override earlier ones.
# Every section matches its node in any namespace (`/**/` is rcl's wildcard for any number of
# namespace tokens), so one file serves a hand in /hand, /left_hand or /robot/right_hand. To
# change one finger of one hand, give a second --params-file after this one with that node's
# full name, e.g. `/left_hand/thumb/force_controller:` (README, "Two hands").

# Shared by every node of the hand.
/**:
  ros__parameters:
    # Nominal sample period T, s (paper: T = 0.2 s). The ADC driver samples at this rate.
    sample_period_s: 0.2

# Shared by the five force controllers: section 5's classical gains (Fig. 7 and 8). The law is
# the MPC: it lowers a grip at the cooling bound without sagging (doc/force_controller.md).
# The paper's controllers (Table 6 TSK, no anti-windup) are config/paper_table6.yaml, a
# second --params-file over this one.
/**/force_controller:
  ros__parameters:
    controller: mpc            # open_loop | p | fp | pi | tsk | mpc
    max_force_n: 0.2           # largest setpoint accepted, N
    output_limit_v: 12.0       # ceiling of the open_loop, p, fp and pi laws, V
    anti_windup: conditional   # none (paper) | conditional | back_calculation (pi, tsk)
    tracking_time_s: 1.0       # back-calculation tracking time, s
    open_loop:
      gain_v2_per_n: 42.592    # 1 / DC gain of Table 2
    p:
      kp: 300.0
    fp:
      kf: 43.0
      kp: 300.0
    pi:
      kp: 300.0
      ki: 70.0
    mpc:
      adapt: false             # estimate the muscle online and predict with it (mpc only)

# thumb: Table 6, Cont. 1.
/**/thumb/force_controller:
  ros__parameters:
    finger: thumb
    mpc:
      v_max_v: 4.5           # the finger's V_max, as tsk.v_max_v
    tsk:
      v_max_v: 4.5
      m_nb_n: -0.1
      sigma_nb_n: 0.010
      sigma_s_n: 0.017
      m_pb_n: 0.020
      sigma_pb_n: 0.002
      kp: 350.0
      ki: 60.0

# index: Table 6, Cont. 2.
/**/index/force_controller:
  ros__parameters:
    finger: index
    mpc:
      v_max_v: 5.0           # the finger's V_max, as tsk.v_max_v
    tsk:
      v_max_v: 5.0
      m_nb_n: -0.1
      sigma_nb_n: 0.010
      sigma_s_n: 0.017
      m_pb_n: 0.030
      sigma_pb_n: 0.002
      kp: 360.0
      ki: 65.0

# middle: Table 6, Cont. 3.
/**/middle/force_controller:
  ros__parameters:
    finger: middle
    mpc:
      v_max_v: 5.5           # the finger's V_max, as tsk.v_max_v
    tsk:
      v_max_v: 5.5
      m_nb_n: -0.1
      sigma_nb_n: 0.010
      sigma_s_n: 0.020
      m_pb_n: 0.037
      sigma_pb_n: 0.002
      kp: 375.0
      ki: 75.0

# ring: Table 6, Cont. 4.
/**/ring/force_controller:
  ros__parameters:
    finger: ring
    mpc:
      v_max_v: 6.0           # the finger's V_max, as tsk.v_max_v
    tsk:
      v_max_v: 6.0
      m_nb_n: -0.1
      sigma_nb_n: 0.010
      sigma_s_n: 0.025
      m_pb_n: 0.045
      sigma_pb_n: 0.002
      kp: 370.0
      ki: 88.0

# little: Table 6, Cont. 5.
/**/little/force_controller:
  ros__parameters:
    finger: little
    mpc:
      v_max_v: 6.5           # the finger's V_max, as tsk.v_max_v
    tsk:
      v_max_v: 6.5
      m_nb_n: -0.1
      sigma_nb_n: 0.010
      sigma_s_n: 0.040
      m_pb_n: 0.100
      sigma_pb_n: 0.010
      kp: 190.0
      ki: 80.0

# The HX711 load-cell driver (doc/load_cell_driver.md). One node samples all five cells.
# Calibration: Omega LCEB-5 (22.24 N, 3 mV/V) at 3.3 V excitation on channel A x128 is
# 3.45e-6 N per count; tare each cell (<ns>/<finger>/tare) and copy offset_counts here.
# The SPI devices are placeholders: set them for the board (each HX711 its own device).
# backend (sim | spidev, default sim) and sim_bus (default: the namespace's own bus) are left to the
# command line (`-p backend:=spidev`), which a node section here would override.
/**/load_cell_driver:
  ros__parameters:
    rate_sps: 10               # 10 | 80, as the RATE pin is wired
    data_ready_timeout_s: 0.12 # s, shared by the five cells per sample
    plausible_force_n: 2.0     # |force| above this is a fault, N
    spike_filter: false        # median of the last 3 valid forces
    fault_threshold: 3         # consecutive faults -> fault state
    clear_threshold: 3         # consecutive valid samples -> cleared
    tare_samples: 10           # samples averaged by the tare service
    diagnostics_period_s: 1.0  # s
    sim_noise_counts: 0.0      # sim: ADC noise, counts (std)
    thumb:  {spi_bus: 1, spi_device: 0, spi_hz: 1000000, gain: A128, offset_counts: 0.0,
             scale_n_per_count: 3.45e-6}
    index:  {spi_bus: 1, spi_device: 1, spi_hz: 1000000, gain: A128, offset_counts: 0.0,
             scale_n_per_count: 3.45e-6}
    middle: {spi_bus: 1, spi_device: 2, spi_hz: 1000000, gain: A128, offset_counts: 0.0,
             scale_n_per_count: 3.45e-6}
    ring:   {spi_bus: 1, spi_device: 3, spi_hz: 1000000, gain: A128, offset_counts: 0.0,
             scale_n_per_count: 3.45e-6}
    little: {spi_bus: 1, spi_device: 4, spi_hz: 1000000, gain: A128, offset_counts: 0.0,
             scale_n_per_count: 3.45e-6}

# The muscle simulator (backend sim, doc/simulation.md): Table 2's first-order model for
# every finger. A finger can override it, e.g. `ring: {model: {a_c: -0.2, b_c: 0.0045}}`.
# Its amplifier and channel map are the physical hardware; they match the DAC driver's.
# sim_bus (default: the namespace's own bus) is left to the command line (`-p sim_bus:=name`).
/**/muscle_sim:
  ros__parameters:
    step_period_s: 0.01        # s, models discretised (ZOH) at this step
    model:
      a_c: -0.1837             # 1/s
      b_c: 0.004313            # N/(V^2 s)
    noise_enabled: false       # paper: 4 mN uniform measurement noise
    noise_n: 0.004             # N peak to peak
    disturbance_enabled: false # paper: 50 mN uniform disturbance on [-d, 0]
    disturbance_n: 0.05        # N
    seed: 0
    supply_v: 12.0             # V, muscle supply rail
    publish_true_force: true   # <ns>/<finger>/true_force
    true_force_period_s: 0.05  # s
    thumb:  {channel: 0, amplifier_gain: 4.0, amplifier_offset_v: 0.0}
    index:  {channel: 1, amplifier_gain: 4.0, amplifier_offset_v: 0.0}
    middle: {channel: 2, amplifier_gain: 4.0, amplifier_offset_v: 0.0}
    ring:   {channel: 3, amplifier_gain: 4.0, amplifier_offset_v: 0.0}
    little: {channel: 4, amplifier_gain: 4.0, amplifier_offset_v: 0.0}

# The TLV5628 DAC / amplifier driver (doc/dac_driver.md). One node drives all five muscles.
# REF 1.25 V, x2 range, amplifier gain 4.0: 0 .. 9.96 V at the muscle in 39 mV steps.
# backend (sim | spidev, default sim) and sim_bus (default: the namespace's own bus) are left to the
# command line (`-p backend:=spidev`), which a node section here would override.
/**/dac_driver:
  ros__parameters:
    spi_bus: 0                 # /dev/spidev0.0
    spi_device: 0
    spi_speed_hz: 500000       # Hz; the TLV5628 allows 1 MHz
    spi_mode: 1                # CPOL 0, CPHA 1: sampled on the falling CLK edge
    spi_bits_per_word: 8       # 8: 16-clock frame, 4 leading zeros | 12
    load_mode: chip_select     # chip_select (CS active-high is LOAD) | gpio
    load_gpio: -1
    ldac_gpio: -1              # -1: LDAC tied low
    update_mode: individual    # individual | simultaneous (needs ldac_gpio on spidev)
    ref1_v: 1.25               # V on REF1 (DACA..DACD)
    ref2_v: 1.25               # V on REF2 (DACE..DACH)
    range_x2: true             # RNG bit
    command_timeout_s: 1.0     # watchdog: 0 V after this long without a command, s
    watchdog_period_s: 0.05    # s
    diagnostics_period_s: 1.0  # s
    log_throttle_s: 2.0        # s between log lines about bad commands, per finger
    # Per finger: channel, amplifier calibration, hardware ceiling, thermal guard.
    # Guard: time constant C/H0 and limit H0 R0 theta_max of the thermal muscle model
    # (doc/thermal_plant.md#the-thermal-guard-from-physics), until measured on the muscles.
    thumb:
      channel: 0               # DACA
      amplifier_gain: 4.0      # muscle V per DAC V
      amplifier_offset_v: 0.0  # V
      v_ceiling_v: 8.0         # V, never exceeded
      guard: {enabled: true, time_constant_s: 5.93, limit_v2: 8.87, derate_start: 0.8}
    index:
      channel: 1               # DACB
      amplifier_gain: 4.0
      amplifier_offset_v: 0.0
      v_ceiling_v: 8.0
      guard: {enabled: true, time_constant_s: 5.93, limit_v2: 8.87, derate_start: 0.8}
    middle:
      channel: 2               # DACC
      amplifier_gain: 4.0
      amplifier_offset_v: 0.0
      v_ceiling_v: 8.0
      guard: {enabled: true, time_constant_s: 5.93, limit_v2: 8.87, derate_start: 0.8}
    ring:
      channel: 3               # DACD
      amplifier_gain: 4.0
      amplifier_offset_v: 0.0
      v_ceiling_v: 8.0
      guard: {enabled: true, time_constant_s: 5.93, limit_v2: 8.87, derate_start: 0.8}
    little:
      channel: 4               # DACE (REF2)
      amplifier_gain: 4.0
      amplifier_offset_v: 0.0
      v_ceiling_v: 8.0
      guard: {enabled: true, time_constant_s: 5.93, limit_v2: 8.87, derate_start: 0.8}

# The PCA9685 PWM driver (doc/pwm_driver.md), used instead of the DAC driver with
# `hand --muscle-driver pwm` or `ros2 launch ... muscle_driver:=pwm`: one low-side MOSFET per
# muscle, duty = V^2 / supply_v^2 in 12-bit steps. backend (sim | i2c, default sim) and
# sim_bus are left to the command line. Ceilings and guards as for the DAC driver.
/**/pwm_driver:
  ros__parameters:
    i2c_bus: 1                 # /dev/i2c-1
    i2c_address: 64            # 0x40: A0-A5 open
    pwm_frequency_hz: 200.0    # Hz, 24-1526
    supply_v: 12.0             # V, the muscle rail the MOSFETs switch
    command_timeout_s: 1.0     # watchdog: 0 V after this long without a command, s
    thumb:  {channel: 0, v_ceiling_v: 8.0}
    index:  {channel: 1, v_ceiling_v: 8.0}
    middle: {channel: 2, v_ceiling_v: 8.0}
    ring:   {channel: 3, v_ceiling_v: 8.0}
    little: {channel: 4, v_ceiling_v: 8.0}
