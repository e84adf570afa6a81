transform:
  translation:
    x: 0.000000
    y: 0.000000
    z: 9.091900
  rotation:
    w: 0.476118096
    x: -0.590868184
    y: 0.499330399
    z: -0.418157269
child_frame_id: camera
header:
  frame_id: world
