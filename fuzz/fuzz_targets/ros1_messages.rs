//! The ROS 1 message decoders (LaserScan, Odometry, TFMessage) on arbitrary bytes.
#![no_main]

use libfuzzer_sys::fuzz_target;
use meshslam_sim::dataset::ros1;

fuzz_target!(|bytes: &[u8]| {
    let _ = ros1::decode_laser_scan(bytes);
    let _ = ros1::decode_odometry(bytes);
    let _ = ros1::decode_tf_message(bytes);
});
