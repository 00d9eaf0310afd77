# studio8: the default simulated studio (holocap simulate --rig). 8 sensor bars bar0..bar7 on a ring
# of radius 2 m at azimuths k*45 deg (bar0 on +z), heights 0.9, 2.0, 1.3, 1.7 m (repeated), each
# looking at the stage centre (0, 1, 0) with a horizontal image x axis; 640x576 depth (fx = fy = 504), 1280x720 colour (fx = fy = 900);
# colour camera 3.2 cm along the depth camera's -x. Generated from capture::MakeStudio8Rig()
# (capture/simulator/studio8_rig.cc) with calib::RigToYaml; simulator_test checks that they agree.
sensors:
  - id: bar0
    serial: "SIM-0000"
    depth:
      size: [640, 576]
      K: [504, 504, 320, 288]
      distortion: {model: none}
      unit_m: 0.001
      range_m: [0.25, 5]
    color:
      size: [1280, 720]
      K: [605, 605, 640, 360]
      distortion: {model: none}
    color_T_depth: [1, 0, 0, 0.032, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]
    world_T_depth: [1, 0, 0, 0, -0, -0.9987523388778446, 0.04993761694389222, 0.9, 0, -0.04993761694389222, -0.9987523388778446, 2, 0, 0, 0, 1]
    time_offset_ns: 0
  - id: bar1
    serial: "SIM-0001"
    depth:
      size: [640, 576]
      K: [504, 504, 320, 288]
      distortion: {model: none}
      unit_m: 0.001
      range_m: [0.25, 5]
    color:
      size: [1280, 720]
      K: [605, 605, 640, 360]
      distortion: {model: none}
    color_T_depth: [1, 0, 0, 0.032, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]
    world_T_depth: [0.7071067811865477, 0.31622776601683794, -0.6324555320336758, 1.414213562373095, 0, -0.894427190999916, -0.4472135954999579, 2, -0.7071067811865476, 0.316227766016838, -0.6324555320336759, 1.4142135623730951, 0, 0, 0, 1]
    time_offset_ns: 0
  - id: bar2
    serial: "SIM-0002"
    depth:
      size: [640, 576]
      K: [504, 504, 320, 288]
      distortion: {model: none}
      unit_m: 0.001
      range_m: [0.25, 5]
    color:
      size: [1280, 720]
      K: [605, 605, 640, 360]
      distortion: {model: none}
    color_T_depth: [1, 0, 0, 0.032, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]
    world_T_depth: [6.123233995736766e-17, 0.14834045293024464, -0.9889363528682975, 2, 0, -0.9889363528682975, -0.14834045293024464, 1.3, -1, 9.083233043254635e-18, -6.05548869550309e-17, 1.2246467991473532e-16, 0, 0, 0, 1]
    time_offset_ns: 0
  - id: bar3
    serial: "SIM-0003"
    depth:
      size: [640, 576]
      K: [504, 504, 320, 288]
      distortion: {model: none}
      unit_m: 0.001
      range_m: [0.25, 5]
    color:
      size: [1280, 720]
      K: [605, 605, 640, 360]
      distortion: {model: none}
    color_T_depth: [1, 0, 0, 0.032, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]
    world_T_depth: [-0.7071067811865475, 0.23359302549309993, -0.6674086442659999, 1.4142135623730951, 0, -0.9438583563660173, -0.33035042472810605, 1.7, -0.7071067811865476, -0.2335930254930999, 0.6674086442659998, -1.414213562373095, 0, 0, 0, 1]
    time_offset_ns: 0
  - id: bar4
    serial: "SIM-0004"
    depth:
      size: [640, 576]
      K: [504, 504, 320, 288]
      distortion: {model: none}
      unit_m: 0.001
      range_m: [0.25, 5]
    color:
      size: [1280, 720]
      K: [605, 605, 640, 360]
      distortion: {model: none}
    color_T_depth: [1, 0, 0, 0.032, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]
    world_T_depth: [-1, -6.115594274738424e-18, -1.223118854947685e-16, 2.4492935982947064e-16, 0, -0.9987523388778446, 0.04993761694389222, 0.9, -1.2246467991473532e-16, 0.04993761694389222, 0.9987523388778446, -2, 0, 0, 0, 1]
    time_offset_ns: 0
  - id: bar5
    serial: "SIM-0005"
    depth:
      size: [640, 576]
      K: [504, 504, 320, 288]
      distortion: {model: none}
      unit_m: 0.001
      range_m: [0.25, 5]
    color:
      size: [1280, 720]
      K: [605, 605, 640, 360]
      distortion: {model: none}
    color_T_depth: [1, 0, 0, 0.032, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]
    world_T_depth: [-0.7071067811865477, -0.3162277660168379, 0.6324555320336758, -1.414213562373095, 0, -0.894427190999916, -0.4472135954999579, 2, 0.7071067811865475, -0.316227766016838, 0.632455532033676, -1.4142135623730954, 0, 0, 0, 1]
    time_offset_ns: 0
  - id: bar6
    serial: "SIM-0006"
    depth:
      size: [640, 576]
      K: [504, 504, 320, 288]
      distortion: {model: none}
      unit_m: 0.001
      range_m: [0.25, 5]
    color:
      size: [1280, 720]
      K: [605, 605, 640, 360]
      distortion: {model: none}
    color_T_depth: [1, 0, 0, 0.032, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]
    world_T_depth: [-1.8369701987210297e-16, -0.14834045293024464, 0.9889363528682975, -2, 0, -0.9889363528682975, -0.14834045293024464, 1.3, 1, -2.7249699129763905e-17, 1.8166466086509268e-16, -3.6739403974420594e-16, 0, 0, 0, 1]
    time_offset_ns: 0
  - id: bar7
    serial: "SIM-0007"
    depth:
      size: [640, 576]
      K: [504, 504, 320, 288]
      distortion: {model: none}
      unit_m: 0.001
      range_m: [0.25, 5]
    color:
      size: [1280, 720]
      K: [605, 605, 640, 360]
      distortion: {model: none}
    color_T_depth: [1, 0, 0, 0.032, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]
    world_T_depth: [0.7071067811865474, -0.2335930254931, 0.667408644266, -1.4142135623730954, -0, -0.9438583563660173, -0.33035042472810605, 1.7, 0.7071067811865477, 0.23359302549309988, -0.6674086442659997, 1.4142135623730947, 0, 0, 0, 1]
    time_offset_ns: 0
