transform:
  translation:
    x: 0.000000
    y: 0.000000
    z: 9.342677
  rotation:
    w: 0.420599445
    x: -0.631217120
    y: 0.534590299
    z: -0.372658377
child_frame_id: camera
header:
  frame_id: world
