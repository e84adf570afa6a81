transform:
  translation:
    x: 0.000000
    y: 0.000000
    z: 9.338433
  rotation:
    w: 0.446320309
    x: -0.613805135
    y: 0.534262897
    z: -0.372296381
child_frame_id: camera
header:
  frame_id: world
