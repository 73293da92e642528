# occupancy aggregate - totals per named group of cameras, from the counts on a Zenoh mesh.
#   occupancy aggregate --config aggregate.yaml [--zenoh-connect tcp/router:7447]... [--http HOST:PORT]
#                       [--stale-after S]
# Publishes {prefix}/_total/{group} (and answers queries there); GET /api/v1/totals[/{group}].
# Unknown keys are errors; a bad file exits 2 with file:line:column.

zenoh:
  mode: client                      # client | peer | router
  connect: [tcp/127.0.0.1:7447]     # the site's router(s); --zenoh-connect replaces this list
  listen: []                        # only for peer/router mode
  scouting: false                   # multicast discovery (off: only the endpoints above)
  key_prefix: occupancy             # the daemons' prefix: {prefix}/{camera}/count

http:
  enabled: true
  host: 127.0.0.1                   # 0.0.0.0 to serve every interface
  port: 8090

stale_after_s: 15                   # a camera without a new count this long is stale: listed, not summed
republish_s: 5                      # totals are published on change and at least this often

# Camera ids are the daemons' ids and must be unique across every daemon on the mesh.
# How counts combine: cameras are summed. Where two cameras see the same area, either
#  - draw each daemon's ROI so the shared area belongs to one camera only, and declare nothing
#    (or `combine: roi`, to document it): the counts are disjoint and summed; or
#  - declare them `combine: max`: the set counts the largest of its fresh members' counts (exact
#    for views that coincide, a lower bound for views that only partly overlap).
# A camera may be in one overlap per group; stale members are left out of the max.
groups:
  ground-floor:
    cameras: [lobby, corridor, cafe-east, cafe-west]
    overlaps:
      - cameras: [cafe-east, cafe-west]   # both cover the whole cafe
        combine: max
  first-floor:
    cameras: [meeting-a, meeting-b]
  building:
    cameras: [lobby, corridor, cafe-east, cafe-west, meeting-a, meeting-b]
    overlaps:
      - cameras: [cafe-east, cafe-west]
        combine: max
