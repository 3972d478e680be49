# camera_ingest: colour + aligned depth + camera_info -> /gnfactor/front/points (base frame).
camera_ingest:
  ros__parameters:
    camera: front
    # Colour, aligned depth (in the colour frame) and camera_info must carry this frame_id, and the
    # calibration entry of the camera must be for it: anything else is rejected (wrong_frame).
    frame_id: front_color_optical_frame
    sync_tolerance_s: 0.02      # RealSense colour/depth of one frame are stamped < 1 ms apart
    max_future_s: 0.5
    max_age_s: 1.0              # replayed bags keep their old stamps: replay profiles set 0
    min_depth_m: 0.01
    max_depth_m: 10.0
    calibration_file: ''        # '' = the latched /calibration topic; a real cell: a YAML file
    process_period_s: 0.5
