# tether_loadgen_smoke_one_fanout_thread: the built-in simulator with one
# fan-out thread walking the pose streams (service.fanout_threads; the
# default is 2).
source: simulator
service:
  fanout_threads: 1
