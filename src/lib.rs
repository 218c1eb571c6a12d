//! evomotion: human-like, torque-efficient reaching motions from an evolved motion-primitive database.
