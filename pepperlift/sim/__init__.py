"""The simulator side: the one module that touches PyBullet and qiBullet (world), Pepper's arm (robot), the task's
ground truth (task), the scene that composes them (scene), the scripted grasp (demo), and qiBullet's mesh installer
(meshes)."""
