# gait_support replay node (gait-support-replay). Use: --ros-args --params-file config/replay.yaml
/**:
  ros__parameters:
    bag: ""                          # MCAP of gait_support_msgs/GaitState (required)
    rate: 1.0                        # factor on the recorded rate; 0 = as fast as possible
    loop: false                      # replay until stopped; trial_time keeps increasing
    start: 0.0                       # s, trial time of the first state to publish
    end: -1.0                        # s, last state (-1: to the end)
    restamp: true                    # header stamp = time of publishing (else the recorded stamp)
    wait_for_subscribers: 0          # publish nothing until this many subscribers on the state topic
    wait_for_support_subscribers: 0  # ... and this many on /gait_support/support
    wait_timeout: 10.0               # s, then publish anyway
    linger: 1.0                      # s to stay up after the last state (reliable delivery)
