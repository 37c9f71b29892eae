# sim_node parameters: the physical gear set of MODEL.md (SI units), the operating point,
# rates, limits and integrator settings. Every key is also declared in the node with a
# descriptor (description with unit, range, read-only where a change needs a restart):
# `ros2 param describe /sim_node <name>`.
/**:
  ros__parameters:
    operating_point:
      # mean pinion torque until the first torque_command (negative loads the coast flank) [N*m]
      torque: 96.25
      # pinion speed until the first speed_command [rad/s]
      speed: 392.7
    rates:
      # full-rate DTE samples per second [Hz] (read-only)
      sample_rate: 20000.0
      # integrator steps per full-rate sample [1] (read-only)
      substeps: 4
      # timer rate: scalar topics and sample batches [Hz] (read-only)
      publish_rate: 100.0
      # diagnostics publish rate [Hz] (read-only)
      diagnostics_rate: 1.0
      # order_amplitudes publish rate (DTE orders 1-5 and A over the impact window) [Hz]
      # (read-only)
      orders_rate: 10.0
    limits:
      # largest accepted |torque command| [N*m]
      torque_max: 2000.0
      # smallest accepted speed command (0: down to standstill) [rad/s]
      speed_min: 0.0
      # speeds below this are standstill: applied as 0, the mesh phase holds [rad/s]
      standstill_speed: 0.05
      # largest accepted speed command [rad/s]
      speed_max: 2000.0
      # torque slew-rate limit (0: none, commands are steps) [N*m/s]
      torque_slew: 0.0
      # speed slew-rate limit (0: none, commands are steps) [rad/s^2]
      speed_slew: 0.0
      # most simulated time integrated per tick [s]
      max_catch_up: 0.1
      # lag behind the clock beyond which the simulation skips ahead [s]
      max_lag: 1.0
    inputs:
      # what drives the speed: 'command' (speed_command, std_msgs/Float64) or 'joint_state'
      # (speed_measured, sensor_msgs/JointState, velocity of inputs.speed_joint) (read-only)
      speed_source: command
      # joint of speed_measured whose velocity is the pinion speed
      speed_joint: pinion
      # what drives the torque: 'command' (torque_command, std_msgs/Float64) or 'wrench'
      # (torque_measured, geometry_msgs/WrenchStamped, torque.x) (read-only)
      torque_source: command
      # transport delay: a measured input acts at its stamp plus this [s]
      delay: 0.02
      # a measured input older than this is stale: the last value holds, /diagnostics warns [s]
      stale_after: 0.5
      # time constant of the first-order filter of the measured speed (0: none) [s]
      speed_time_constant: 0.01
    # mesh periods in the sliding window of impact_state and A [1] (read-only)
    impact_window_periods: 20.0
    publish:
      # dte and mesh_force per tick: 'mean' of its full-rate samples (no aliasing of the mesh
      # frequency) or the 'last' one
      reduction: mean
    record:
      # record every topic, the full-rate samples and the run's events to a rosbag2 bag
      # directory of MCAP files (also ~/set_recording)
      enabled: false
      # directory the bags go in (one bag directory per recording, named by start time)
      path: recordings
      # chunk compression: zstd, lz4 or none
      compression: zstd
      # chunk size before compression [bytes]
      chunk_size: 1048576
      # start a new file beyond this size (0: never) [bytes]
      split_size: 0
      # start a new file after this long (0: never) [s]
      split_duration: 0.0
      # also write every full-rate sample as its own stamped message (dte_full, for viewers
      # that cannot plot a batch: 20 000 messages a second; dte_samples holds every sample)
      per_sample: false
      # the rig's topics to record in the bag too, any installed message type, e.g.
      # [/rig/encoders, /rig/te] ('' for none)
      topics: ['']
    full_rate:
      # also publish every sample on dte_full (Vector3Stamped; costs CPU) (read-only)
      per_sample_topic: false
      # also publish the bearing forces: pinion_bearing and gear_bearing per tick,
      # bearing_samples at full rate (costs CPU) (read-only)
      bearings: false
      # also publish encoder_samples: both shaft angles with their vibratory rotation at
      # every full-rate sample (costs CPU) (read-only)
      encoders: false
    # Virtual accelerometers on the bearing housings (accel_samples at full rate, accel_rms
    # per tick): the bearing force in a direction through a modal housing, then the sensor.
    # All read-only. names: the channels ('' for none); each NAME has the keys below.
    accelerometers:
      names: [pinion_radial, gear_radial]
      # seed of the sensor noise (the same seed, the same noise)
      seed: 0
      pinion_radial:
        # whose bearing housing it sits on: 'pinion' or 'gear'
        bearing: pinion
        # measuring direction in the paper's frame (X, Y, Z; normalised)
        direction: [0.0, 0.0, 1.0]
        # 'modal' (the modes below) or 'rigid' (no modes: the body acceleration itself)
        housing: modal
        modes:
          # natural frequencies [Hz], damping ratios (0 < zeta <= 1) and modal gains
          # (accelerance above the resonance, 1/modal mass) [(m/s^2)/N], one per mode: a
          # placeholder housing mode to fit to the rig's FRF or impact test (or calibrate)
          frequency: [5000.0]
          damping: [0.05]
          gain: [0.25]
        # sensor sensitivity (0: the signal in m/s^2, otherwise in V) [mV/g]
        sensitivity: 0.0
        # RMS of white sensor noise at the sample rate [m/s^2]
        noise: 0.0
        # the sensor -3 dB low-pass, second-order Butterworth (0: none) [Hz]
        bandwidth: 0.0
      gear_radial:
        bearing: gear
        direction: [0.0, 0.0, 1.0]
        housing: modal
        modes:
          frequency: [5000.0]
          damping: [0.05]
          gain: [0.25]
        sensitivity: 0.0
        noise: 0.0
        bandwidth: 0.0
    condition:
      # publish the condition indicators of the DTE per shaft (rms, kurtosis, crest factor, FM0, FM4, NA4, M6A, SER, the peak tooth) on /diagnostics once a record (read-only)
      enabled: true
      # seconds of samples per condition record (at least 4 revolutions of the gear) [s] (read-only)
      record_s: 1.0
      rig:
        # a rig's accelerometer whose condition indicators sim_node computes live beside the twin's: accel:TOPIC.FIELD of an Imu (linear_acceleration.x|y|z), AccelStamped (accel.linear.x|y|z) or Float64, or accel:TOPIC.CHANNEL of PointCloud2 batches ('' for none) (read-only)
        signal: ''
        # the rig's shaft angle for condition.rig.signal: tach:TOPIC:N[:SHAFT] (a TimeReference a pulse, or batches of pulse times; N pulses a revolution) or encoder:TOPIC[:JOINT[:SHAFT]] (JointState position) (read-only)
        angle: ''
        # a rig's record is steady while the measured shaft's speed stays within this fraction of its median [1] (read-only)
        speed_band: 0.05
      alarm:
        # WARN and ERROR levels of FM4 of a rig's record (3 for a healthy gear; 0: none) [1] (read-only)
        fm4: [5.5, 7.0]
        # WARN and ERROR levels of NA4 of a rig's record (3 for a healthy gear; 0: none; its trend form assumes a steady operating point) [1] (read-only)
        na4: [0.0, 0.0]
        # WARN and ERROR levels of SER of a rig's record (from the rig's healthy baseline; 0: none) [1] (read-only)
        ser: [0.0, 0.0]
        # an alarm clears once its indicator falls this fraction below the level [1] (read-only)
        hysteresis: 0.1
    track:
      # fit track.parameters to the rig's encoders while the twin runs (README: Tracking): estimates on track, alarms on /diagnostics (read-only)
      enabled: false
      # the gear parameters tracked: stiffnesses, dampings, the backlash, harmonics (gear.khm1, gear.ch, gear.backlash_half, gear.e_r[0], ...) (read-only)
      parameters: [gear.khm1]
      # the rig's two shaft encoders: encoders:TOPIC[:PINION,GEAR] (JointState naming both joints, or PointCloud2 batches of both) (read-only)
      signal: ''
      # seconds of signal each estimate is fitted to (at least a mesh period) [s] (read-only)
      window: 0.5
      # seconds between estimates [s] (read-only)
      every: 0.5
      # seconds run before each window and not compared (the window's start transient) [s] (read-only)
      skip: 0.2
      # the random walk an estimate may take, relative per sqrt(s) (larger follows a drift sooner, noisier) [1/sqrt(s)] (read-only)
      drift: 0.003
      # a parameter whose window's relative standard error exceeds this is not determined there: held [1] (read-only)
      max_se: 0.05
      # a window whose residual rms exceeds this fraction of the signal's is one the model does not follow: held [1] (read-only)
      max_residual: 0.3
      # a window whose residual's lag-1 autocorrelation exceeds this is one the model does not follow (what is left is structure, not the sensors' noise): held [1] (read-only)
      max_correlation: 0.3
      # the change detector's reference value, in standard errors [1] (read-only)
      cusum_k: 0.5
      # days of healthy running per false detection (sets the detector's threshold) [d] (read-only)
      false_alarm_days: 30.0
      # seconds the twin runs past a window's end without the signal before the window is given up [s] (read-only)
      signal_timeout: 2.0
      alarm:
        # relative change from the parameter file that raises a WARN once a change is detected [1] (read-only)
        warn: 0.05
        # relative change that raises an ERROR [1] (read-only)
        error: 0.1
        # an alarm clears once the change falls this fraction below its level [1] (read-only)
        hysteresis: 0.2
    tachometer:
      # the shaft of the tachometer: 'pinion', 'gear' or 'none' (read-only)
      shaft: pinion
      # pulses per revolution: one pulse each time the shaft passes 2 pi k / N (read-only)
      pulses_per_rev: 10
    preset:
      # '' uses gear.*; paper-light or paper-heavy runs that dimensionless case as a physical set with natural frequency preset.omega_n (read-only)
      name: ''
      # natural frequency of the preset case [rad/s] (read-only)
      omega_n: 14142.13562373095
      # dimensionless mesh frequency of the preset case (sets the speed) [1] (read-only)
      omega_h: 1.0
    faults:
      # Tooth faults of the pinion and the gear (README, Tooth faults); settable live.
      # total contact ratio: mesh cycles a tooth stays in mesh (the load shares of the tooth faults) [1]
      contact_ratio: 2.5
      pinion:
        # pinion: the damaged tooth, 1..Z (0: none); the crack and the spall are on it
        tooth: 0
        # pinion: crack: fraction of the flank's mesh stiffness lost at the tooth's full load share [1]
        stiffness_loss: 0.0
        # pinion: the flank of the crack and the spall: 'drive', 'coast' or 'both'
        flank: drive
        # pinion: spall (pitting): the deviation of the tooth's flank surface (a TE on that flank) at its full load share [m]
        spall_depth: 0.0
        # pinion: pitch error of every tooth, Z values ([0.0]: none) [m]
        pitch_errors: [0.0]
        # pinion: runout: amplitude of the once-per-revolution TE [m]
        runout: 0.0
      gear:
        # gear: the damaged tooth, 1..Z (0: none); the crack and the spall are on it
        tooth: 0
        # gear: crack: fraction of the flank's mesh stiffness lost at the tooth's full load share [1]
        stiffness_loss: 0.0
        # gear: the flank of the crack and the spall: 'drive', 'coast' or 'both'
        flank: drive
        # gear: spall (pitting): the deviation of the tooth's flank surface (a TE on that flank) at its full load share [m]
        spall_depth: 0.0
        # gear: pitch error of every tooth, Z values ([0.0]: none) [m]
        pitch_errors: [0.0]
        # gear: runout: amplitude of the once-per-revolution TE [m]
        runout: 0.0
    gear:
      # mean pitch radius of the pinion [m]
      rm1: 0.055
      # mean pitch radius of the gear [m]
      rm2: 0.061111111111111116
      # mass of the pinion [kg]
      m1: 4.0
      # mass of the gear [kg]
      m2: 4.0
      # moment of inertia of the pinion about its axis [kg*m^2]
      I1x: 0.00605
      # moment of inertia of the gear about its axis [kg*m^2]
      I2y: 0.007469135802469137
      # bearing stiffness of the pinion along X [N/m]
      K_1x: 800000000.0
      # bearing damping of the pinion along X [N*s/m]
      C_1x: 1131.370849898476
      # bearing stiffness of the pinion along Y [N/m]
      K_1y: 800000000.0
      # bearing damping of the pinion along Y [N*s/m]
      C_1y: 1131.370849898476
      # bearing stiffness of the pinion along Z [N/m]
      K_1z: 800000000.0
      # bearing damping of the pinion along Z [N*s/m]
      C_1z: 1131.370849898476
      # bearing stiffness of the gear along X [N/m]
      K_2x: 800000000.0
      # bearing damping of the gear along X [N*s/m]
      C_2x: 1131.370849898476
      # bearing stiffness of the gear along Y [N/m]
      K_2y: 800000000.0
      # bearing damping of the gear along Y [N*s/m]
      C_2y: 1131.370849898476
      # bearing stiffness of the gear along Z [N/m]
      K_2z: 800000000.0
      # bearing damping of the gear along Z [N*s/m]
      C_2z: 1131.370849898476
      # mean mesh stiffness of the drive flank [N/m]
      khm1: 200000000.0
      # mean mesh stiffness of the coast flank [N/m]
      khm2: 200000000.0
      # drive-flank stiffness harmonics, r = 1, 2, ... [N/m]
      khr1: [40000000.0]
      # coast-flank stiffness harmonics, r = 1, 2, ... [N/m]
      khr2: [40000000.0]
      # phases of the drive-flank stiffness harmonics [rad]
      phi_hr1: [0.0]
      # phases of the coast-flank stiffness harmonics [rad]
      phi_hr2: [0.0]
      # mesh damping [N*s/m]
      ch: 1414.213562373095
      # half backlash b [m]
      backlash_half: 3.5e-05
      # static transmission error harmonics, r = 1, 2, ... [m]
      e_r: [1.75e-05]
      # phases of the static transmission error harmonics [rad]
      phi_e: [0.0]
      # input torque ripple amplitudes at r * omega_T [N*m]
      T1v: [0.0]
      # torque ripple base frequency [rad/s]
      omega_T: 0.0
      # gear geometry: alpha_n_deg [deg or teeth] (read-only)
      alpha_n_deg: 20.0
      # gear geometry: beta_m_deg [deg or teeth] (read-only)
      beta_m_deg: 35.0
      # gear geometry: z1 [deg or teeth] (read-only)
      z1: 36
      # gear geometry: z2 [deg or teeth] (read-only)
      z2: 40
      # gear geometry: shaft_angle_deg [deg or teeth] (read-only)
      shaft_angle_deg: 90.0
