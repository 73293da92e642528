"""fisheye occupancy's edge daemon: camera sources -> detection -> counts -> H.264 -> Zenoh and HTTP."""
