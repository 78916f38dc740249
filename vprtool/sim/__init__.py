"""vprtool.sim — the simulator behind ``vprtool sim`` (entry point: ``vprtool.pipeline.sim.simulate``).

world / worlds   planar world model (walls, furniture prisms, people) and the lab/office/willow
                 worlds or any map_server map
raycast          vectorised ray casting: segments, circles, grids (DDA + sphere tracing)
camera, textures 2.5-D ray-cast RGB camera (D435-like) and the procedural texture family
lidar            RPLidar-A1-like scanner; odometry: drift from the odometry noise model
robot            Kobuki-like motion primitives and mapping-route planning
dynamic          moved furniture, walking people, trial positions
mapbuild         SLAM-like occupancy map from the mapping run's scans
record           one run into a bag + Vicon-like ground truth
"""
