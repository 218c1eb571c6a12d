//! Human demonstrations: import of motion-capture reaches and retargeting to the robot.
