# bag_record: `ros2 bag record` into a new rosbag2 mcap folder (gnfactor_ros.nodes.bag_record).
# e.g. `-p output:=runs/rec1 -p all_cell_topics:=true`, or `-p "topics:=[/instruction]"`.
bag_record:
  ros__parameters:
    output: runs/recording         # a new (or empty) folder
    topics: []                     # topics to record (with or instead of all_cell_topics)
    all_cell_topics: false         # record the cell contract: robot, language, calibration and
                                   # front/left/right camera topics (msgs_doc/topics.md)
