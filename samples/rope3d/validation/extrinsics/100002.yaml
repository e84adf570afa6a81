transform:
  translation:
    x: 0.000000
    y: 0.000000
    z: 9.290221
  rotation:
    w: 0.419996414
    x: -0.505621854
    y: 0.591827530
    z: -0.466572318
child_frame_id: camera
header:
  frame_id: world
