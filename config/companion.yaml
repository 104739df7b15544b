# apf-companion daemon config: every key, its unit and its default. Every key is optional; an
# unknown key is an error. Check a file with:  apf-companion check-config FILE
# Positions are local NED (x north, y east, z down), metres; a point is [x, y] or [x, y, z].

vehicle:
  id: vehicle1                        # <vid> in the Zenoh keys apf/<vid>/...; default vehicle1
  # pymavlink URL: udpin:HOST:PORT (listen), udpout:HOST:PORT (send to), udp:HOST:PORT (listen),
  # tcp:HOST:PORT, or a serial device: /dev/ttyAMA0 (a Pi's UART), /dev/ttyUSB0, /dev/ttyACM0
  # (USB), /dev/serial/by-id/... (a name that survives re-plugging), optionally with ,BAUD
  # (/dev/ttyACM0,57600: then leave baud out). A serial device must exist for check-config; run
  # waits for one that is not there yet and reopens it when it comes back (USB unplugged).
  # Default udpin:127.0.0.1:14540.
  mavlink_url: udpin:127.0.0.1:14540
  baud: 921600                        # serial only, bit/s: the autopilot's SERIALn_BAUD / SER_TELn_BAUD; default 921600
  system_id: 1                        # our MAVLink system id (the vehicle's own); default 1
  component_id: 191                   # our component id, MAV_COMP_ID_ONBOARD_COMPUTER; default 191
  target_system: 1                    # the autopilot's system id; nothing else is believed; default 1
  target_component: 1                 # the autopilot's component id; default 1
  link_timeout_s: 3.0                 # no HEARTBEAT for this long -> failsafe, s; default 3.0
  radius_m: 0.5                       # the vehicle's own radius, m; default 0.5
  auto_mode: false                    # switch to GUIDED (ArduPilot) / OFFBOARD (PX4) itself; default false
  auto_arm: false                     # arm and take off itself (see mission.takeoff_altitude_m); default false
  signing:
    # MAVLink 2 signing: a file holding the 32-byte key as 64 hex digits, mode 0600 or stricter
    # (refused if group or others may read or write it). Relative to this file. Default: no signing.
    key_file: null
    link_id: 0                        # our signing link id, 0..255; default 0

zenoh:
  prefix: apf                         # first chunk of every key expression; default apf
  mode: peer                          # peer | client | router; default peer
  listen: [tcp/127.0.0.1:0]           # endpoints to listen on; default [tcp/127.0.0.1:0] (any free port)
  connect: []                         # endpoints to connect to (routers, peers); default []
  config_file: null                   # a full Zenoh JSON5 config (TLS, access control); relative to this file

planner:                              # as in scenario files; every key optional
  kind: modified                      # apf (classic) | modified (the paper's); default modified
  k_s: 1.1                            # attraction gain; default 1.1
  z: null                             # repulsion gain; default (null) k_s * g0^(4 - m)
  # g0: influence distance beyond the keep-out, m: the repulsion acts where the clearance beyond
  # radius_m + 1.5 x safety_margin_m (the planner's robot radius) is below g0. It must be at least
  # the stopping distance max_speed_m_s^2 / (2 max_accel_m_s2), so that a vehicle entering the
  # field at full speed can stop before the keep-out; check-config refuses less. The defaults
  # meet it exactly: 2^2 / (2 x 2) = 1.0 m. Raise g0 with the speed.
  g0: 1.0                             # m; default 1.0
  m: 2.0                              # regulative exponent (modified only); default 2.0
  step: 0.1                           # step length, m; default 0.1
  goal_tolerance: null                # planner's reached distance, m; default (null) step
  escape: true                        # leave local minima; default true
  # route: a global route over the fused map (obstacles grown by the planner's keep-out, unseen
  # space free) hands the APF its sub-goals: which way round, through which door; replanned when
  # the map blocks it, at most once a second otherwise. A goal no route reaches holds ("goal
  # unreachable"). false: the APF flies straight at the goal as before (README, "The route").
  route: true                         # default true
  max_steps: 10000                    # offline runs give up after this many steps; default 10000

control:
  rate_hz: 20                         # SET_POSITION_TARGET_LOCAL_NED rate, Hz; default 20
  max_speed_m_s: 2.0                  # speed limit and velocity feed-forward bound, m/s (see planner.g0); default 2.0
  max_accel_m_s2: 2.0                 # braking used for stopping distances (v^2 / 2a; see planner.g0), m/s^2; default 2.0
  position_timeout_s: 0.5             # LOCAL_POSITION_NED older than this -> holding, s; default 0.5
  safety_margin_m: 0.5                # clearance beyond vehicle.radius_m, m; default 0.5
  yaw: hold                           # hold (keep heading) | travel (face the direction of travel); default hold
  geofence:                           # every part optional; setpoints never leave it
    polygon: null                     # [[x, y], ...] local NED vertices, m, at least 3; default none
    min_altitude_m: null              # lowest setpoint altitude, m up (-z); default none
    max_altitude_m: null              # highest setpoint altitude, m up (-z); default none

mission:
  goal: null                          # [x, y] or [x, y, z], m; default none (idle until a Zenoh goal)
  waypoints: []                       # [[x, y, z], ...] flown in order, instead of goal; default []
  goal_tolerance_m: null              # reached within this, m; default (null) planner's tolerance
  takeoff_altitude_m: 5.0             # with auto_arm on the ground, take off to this, m up; default 5.0
  # Every goal and waypoint (this file's, Zenoh's) is refused below min_altitude_m above home or
  # farther than max_distance_m from home (horizontally). Home is HOME_POSITION once the autopilot
  # has sent it, else the local NED origin (check-config judges this file's goals from the origin).
  # NED z is down: 5 m up is z = -5. A landing is the autopilot's LAND, never a goal at the ground.
  min_altitude_m: 1.0                 # m above home; default 1.0
  max_distance_m: 1000.0              # m from home; default 1000
  source: config                      # config: the goal / waypoints above and Zenoh goals; autopilot:
                                      # the mission stored on the autopilot (uploaded from QGC or
                                      # Mission Planner), downloaded each time a mission starts:
                                      # with auto_arm at once, when the pilot switches to GUIDED /
                                      # OFFBOARD while idle, or on {"mission": "start"}; default config

status:
  rate_hz: 5                          # apf/<vid>/status publication rate, Hz; default 5

feeds:
  default_ttl_s: 1.0                  # validity of a report without ttl, s; default 1.0
  sources: {}                         # per feed: <src>: {policy: required | optional, ttl_s: S}
  #  lidar: {policy: required, ttl_s: 0.5}   # required: hold while it is silent or expired
  other_vehicle_radius_m: 1.0         # other vehicles are spheres of this radius, m; default 1.0
  max_sources: 64                     # distinct sources accepted; default 64
  max_primitives: 20000               # primitives in one report; default 20000
  max_points: 300000                  # points in one report; default 300000
  max_payload_bytes: 8388608          # larger payloads are rejected before decoding, bytes; default 8 MiB
  max_future_s: 2.0                   # stamps further ahead of our clock are rejected, s; default 2.0
  max_coordinate_m: 1000000.0         # reports and goals with a coordinate (or radius) beyond +-this are rejected, m; default 1e6

proximity:                            # MAVLink proximity both ways (README "Proximity")
  to_autopilot_hz: 10                 # OBSTACLE_DISTANCE (72 x 5 deg, body FRD) from the Zenoh/ROS picture, Hz; 0 = off; default 10
  min_distance_m: 0.2                 # the message's min_distance; closer surfaces read this, m; default 0.2
  max_distance_m: 30                  # the message's max_distance; beyond it a sector reads "none", m; default 30
  from_autopilot: true                # fuse the link's DISTANCE_SENSOR / OBSTACLE_DISTANCE as source "mavlink"; default true

ros2:
  # ROS 2 topics read straight off rmw_zenoh (no ROS on this side, no bridge). The service
  # subscribes to <domain_id>/<topic without its leading slash>/<DDS type>/* (any type hash).
  domain_id: 0                        # ROS_DOMAIN_ID, 0..232; default 0
  topics: []                          # default []; each entry:
  #  - topic: /scan                   # fully qualified topic name (required)
  #    type: sensor_msgs/msg/LaserScan  # LaserScan | PointCloud2 | Range | Image (depth), as sensor_msgs/msg/<T> (required)
  #    camera_info: null              # Image only (required there): its sensor_msgs/msg/CameraInfo topic
  #    source: lidar                  # its source name: status sources, feeds.sources.<src> (required; unique)
  #    frame: sensor                  # sensor: mounted on the vehicle; map_enu: x east, y north, z up
  #                                   #   about the autopilot's local NED origin; default sensor
  #    mount:                         # sensor only: pose of header.frame_id in base_link (REP-103:
  #      xyz: [0.10, 0.0, -0.05]      #   x forward, y left, z up), m, as tf2_echo base_link <frame_id>
  #      rpy_deg: [0.0, 0.0, 0.0]     #   roll, pitch, yaw, deg; default zero pose
  #    ttl_s: 0.5                     # shorthand for feeds.sources.<src>.ttl_s (not both); optional
  #    stamp: header                  # header: header.stamp (unix time; far-past stamps are stale);
  #                                   #   receipt: time of arrival (a sender on simulated time); default header
  #    crop_box:                      # sensor only: returns inside this base_link box (x forward,
  #      min: [-0.4, -0.4, -0.3]      #   y left, z up; m) are the vehicle itself (legs, props, a
  #      max: [0.4, 0.4, 0.2]         #   gimbal) and are ignored; default none
  #    min_height_m: 0.3              # returns lower than this above the local origin's altitude
  #                                   #   (flat ground) are the floor: ignored; default none
  #    memory_s: null                 # LaserScan / Image on frame: sensor: keep returns in the world
  #                                   #   this long after they leave the view (cleared where the
  #                                   #   sensor sees free space through them), s; default none
  #    max_rate_hz: null              # LaserScan / Image on frame: sensor, no memory_s: fuse at most
  #                                   #   this many a second (one that brings an obstacle closer at
  #                                   #   once; at least 2 / ttl), Hz; default none (every tick)

fleet:
  # The other vehicles (their apf/<vid>/state) and how this one gives way to them (README, "A
  # fleet on Zenoh routers"). Every vehicle of a fleet should run the same fleet keys.
  members: []                         # vehicle ids whose state is taken; others are ignored and counted (status fleet.ignored_states); default [] (every vehicle)
  horizon_s: 3.0                      # another vehicle is kept outside both radii and both margins this long ahead, s; default 3.0
  keep_right_deg: 15.0                # in a conflict the planner's velocity turns right this much, deg (0..45); default 15.0
  state_rate_hz: 5.0                  # apf/<vid>/state published at this rate (receivers move it on by its velocity for its age), Hz; default 5.0
record:
  # The flight recorder (docs/recording.md): MCAP files for Foxglove / Lichtblick, and the same
  # channels live over Foxglove's WebSocket protocol. Off unless dir or live_port is set.
  dir: null                           # MCAP files go here, flight-<UTC start>.mcap (relative: to this file); default null: no file
  max_file_mb: 64                     # a file is closed and the next one begun past this size, MB; default 64
  max_total_mb: 1024                  # the oldest flight*.mcap of dir go past this total, MB (>= max_file_mb); default 1024
  live_port: 0                        # the live view's TCP port (Foxglove: Open connection, ws://HOST:PORT); 0 = off; default 0
  live_host: 127.0.0.1                # the address it binds to: loopback unless you name another (README "Recording"); default 127.0.0.1
