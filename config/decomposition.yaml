# gait_support decomposition node (gait-support-decomposition).
/**:
  ros__parameters:
    model: "default"         # "default" (embedded 23-DOF, 54-muscle model) or an .osim path
    actuators: ""            # with an .osim model: CMC actuators (.xml) or Actuation_force.sto
    contacts: ""             # a contacts file (JSON, from import-opensim --contact points): the
                             # model's contact points
    contact_model: "points"  # points (seed: spring points > threshold held still) | rolling
                             # (OpenSim IAA: rolling contact at the COP) | weld (hindfoot in foot-flat)
    threshold_bw: 0.01       # enforce contact points whose vertical force exceeds this × body weight
    regularization: 0.0      # δ of Eq. 6's ε = δ·λmax(A)²; 0 = the exact ε → 0⁺ limit
    publish_groups: true     # std_msgs/Float64 per muscle group on /gait_support/groups/*
    groups_rate: 100.0       # Hz of trial time, at most, for the groups/* topics (only while subscribed)
    drain_max: 50            # states taken from the queue at a time (per wake-up of the wait)
    wait_for_output: 2.0     # s: take states once a subscriber of the frames matched (or after this)
    stop_after: 0            # exit after this many states, decomposed or rejected (0: never)
