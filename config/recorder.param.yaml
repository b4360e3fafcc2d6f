# Parameters of the recorder node
/**:
  ros__parameters:
    # read-only (read at start)
    bag: ""                     # bag directory to create ('' = bags/ems_dp_<date>_<time>)
    chunk_size: 1048576         # bytes per MCAP chunk
    compression: zstd           # zstd | lz4 | none
    # live
    flush_period: 2.0           # s (wall): close a chunk at least this often (a crash loses at most this)
