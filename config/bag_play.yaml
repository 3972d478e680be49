# bag_play: `ros2 bag play` for the cell's rosbag2 mcap bags (gnfactor_ros.nodes.bag_play).
# Override with --params-file or -p, e.g. `-p bag:=bags/push_button_v00_s0000 -p rate:=2.0`.
bag_play:
  ros__parameters:
    bag: bags                      # a bag folder, a .mcap, or a folder of bags (sorted)
    rate: 1.0                      # playback speed factor
    loop: false
    topics: []                     # empty = every topic of the bag
    exclude_topics: []
    remap: []                      # e.g. ['/front/color/image_raw:=/replay/front/image']
    start_delay_s: 1.0             # let subscribers match the new publishers first
    wait_for_subscribers: []       # e.g. [/instruction]: play once the policy listens
    ready_timeout_s: 120.0         # then play anyway, naming the topics nobody listens to
    restamp: false                 # true: header stamps shifted to the play start (now)
    pause_between_bags_s: 0.0
    exit_when_done: true           # exit 0 after the last bag
