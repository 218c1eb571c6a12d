//! Online synthesis of one reach from the selected primitives (paper eq. 5).
