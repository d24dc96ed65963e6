"""gcs.gesture: fly a vehicle with one hand in front of a webcam.

The pipeline is split so that each stage can be tested and swapped on its own:

- `sources`    frames from a camera index, a video file or a folder of images (one interface);
- `detector`   pure: frame -> `HandObservation` (skin segmentation, contour, hull, defects,
               palm centre/radius, finger count, centre, size, tilt, confidence);
- `fingers`    contour features and the fitted finger-count model the detector uses;
- `classifier` pure: observation stream + time -> debounced, smoothed `GestureState`;
- `policy`     pure: gesture state + time -> setpoints and actions (dead-man, lost hand, clamps);
- `sender`     pymavlink: GUIDED mode, SET_ATTITUDE_TARGET / SET_POSITION_TARGET_LOCAL_NED;
- `synthetic`  generated (drawn, clearly synthetic) hand frames with known finger counts;
- `evaluate`   finger-count accuracy and confusion matrix on a labelled image folder;
- `cli`        the `gcs gesture` command.
"""
