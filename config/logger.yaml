# gait_support logger node (gait-support-logger).
/**:
  ros__parameters:
    output: "out/support.mcap"   # MCAP file to write (ros2 profile)
    topics: ["/gait_support/state", "/gait_support/layout", "/gait_support/support",
             "/gait_support/status"]
    rrd: ""                      # Rerun .rrd file to write ("" for none)
    rerun_connect: ""            # a Rerun viewer's gRPC URL, e.g. rerun+http://127.0.0.1:9876/proxy
    compression: "zstd"          # chunks: zstd | lz4 (~1/3 of zstd's CPU per chunk, ~15 % bigger) | none
    chunk_size: 524288           # bytes; at most one chunk (and 1 s, see bag.py) lost on kill -9
    flush_interval: 1.0          # s: a chunk is closed at least this often, even when idle
    rerun_flush_timeout: 2.0     # s to wait for a Rerun viewer at shutdown
    drain_max: 50                # messages taken from each queue at a time (per wake-up)
    split_duration: 0.0          # s per file (0: one file); either split set: OUTPUT_0.mcap, _1, ...
    split_size: 0                # bytes per file (0: no limit); each file complete, layout first
    stop_after: 0                # exit once this many states and frames are in (rejected ones count)
    # Rerun (rrd / rerun_connect): 3D view and plot rates
    model: "default"             # skeleton of the 3D view ('default' or an .osim; as the decomposition)
    rerun_state_rate: 50.0       # Hz (wall time) of states decoded for the 3D view; 0: no 3D
    rerun_plot_rate: 0.0         # Hz (trial time) kept in the plots; 0: every frame. 250 makes a
                                 # 1 kHz stream ~18 MB of .rrd per minute instead of ~60
