//! Hand-written ROS 1 message deserializers for the three message types the benchmark bags
//! carry. No maintained crate decodes ROS 1 serialisation without a ROS install or code
//! generation from .msg files, and these layouts are frozen (ROS 1 is end-of-life), so a
//! small explicit decoder is the robust choice.
//!
//! ROS 1 serialisation: little-endian, no padding; `string` and variable arrays are a `u32`
//! length followed by the elements; fixed arrays (`float64[36]`) have no length prefix;
//! `time` is `u32 sec, u32 nsec`.
//!
//! - `std_msgs/Header`: `u32 seq, time stamp, string frame_id`.
//! - `sensor_msgs/LaserScan`: `Header, f32 angle_min, angle_max, angle_increment,
//!   time_increment, scan_time, range_min, range_max, f32[] ranges, f32[] intensities`.
//! - `nav_msgs/Odometry`: `Header, string child_frame_id, PoseWithCovariance (Point f64 x3,
//!   Quaternion f64 x,y,z,w, f64[36]), TwistWithCovariance (Vector3 f64 x3 linear,
//!   Vector3 f64 x3 angular, f64[36])`.
//! - `tf2_msgs/TFMessage`: `TransformStamped[]`, each `Header, string child_frame_id,
//!   Vector3 translation (f64 x3), Quaternion rotation (f64 x,y,z,w)`.
//!
//! Every read is bounds-checked: truncated or corrupt data gives an error naming the field,
//! never a panic.

/// What went wrong decoding a message.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{message}: {what} at byte {offset}")]
pub struct DecodeError {
    pub message: &'static str,
    pub what: String,
    pub offset: usize,
}

struct Reader<'a> {
    data: &'a [u8],
    pos: usize,
    message: &'static str,
}

impl<'a> Reader<'a> {
    fn new(data: &'a [u8], message: &'static str) -> Self {
        Self {
            data,
            pos: 0,
            message,
        }
    }

    fn err(&self, what: String) -> DecodeError {
        DecodeError {
            message: self.message,
            what,
            offset: self.pos,
        }
    }

    fn bytes(&mut self, n: usize, field: &str) -> Result<&'a [u8], DecodeError> {
        let end = self
            .pos
            .checked_add(n)
            .filter(|&e| e <= self.data.len())
            .ok_or_else(|| {
                self.err(format!(
                    "truncated in {field} (needs {n} bytes, {} left)",
                    self.data.len() - self.pos
                ))
            })?;
        let s = &self.data[self.pos..end];
        self.pos = end;
        Ok(s)
    }

    fn array<const N: usize>(&mut self, field: &str) -> Result<[u8; N], DecodeError> {
        let b = self.bytes(N, field)?;
        let mut a = [0u8; N];
        a.copy_from_slice(b);
        Ok(a)
    }

    fn u32(&mut self, field: &str) -> Result<u32, DecodeError> {
        Ok(u32::from_le_bytes(self.array(field)?))
    }

    fn f32(&mut self, field: &str) -> Result<f32, DecodeError> {
        Ok(f32::from_le_bytes(self.array(field)?))
    }

    fn f64(&mut self, field: &str) -> Result<f64, DecodeError> {
        Ok(f64::from_le_bytes(self.array(field)?))
    }

    fn len(&mut self, field: &str, elem_size: usize) -> Result<usize, DecodeError> {
        let n = self.u32(field)? as usize;
        let left = self.data.len() - self.pos;
        if n.saturating_mul(elem_size) > left {
            return Err(self.err(format!(
                "{field} claims {n} elements, only {left} bytes left"
            )));
        }
        Ok(n)
    }

    fn string(&mut self, field: &str) -> Result<String, DecodeError> {
        let n = self.len(field, 1)?;
        let b = self.bytes(n, field)?;
        String::from_utf8(b.to_vec()).map_err(|_| self.err(format!("{field} is not UTF-8")))
    }

    fn f32_array(&mut self, field: &str) -> Result<Vec<f32>, DecodeError> {
        let n = self.len(field, 4)?;
        (0..n).map(|_| self.f32(field)).collect()
    }

    fn skip(&mut self, n: usize, field: &str) -> Result<(), DecodeError> {
        self.bytes(n, field).map(|_| ())
    }

    fn header(&mut self) -> Result<Header, DecodeError> {
        let seq = self.u32("header.seq")?;
        let sec = self.u32("header.stamp.sec")?;
        let nsec = self.u32("header.stamp.nsec")?;
        if nsec >= 1_000_000_000 {
            return Err(self.err(format!("header.stamp.nsec = {nsec} is not below 1e9")));
        }
        let frame_id = self.string("header.frame_id")?;
        Ok(Header {
            seq,
            stamp_ns: u64::from(sec) * 1_000_000_000 + u64::from(nsec),
            frame_id,
        })
    }

    fn quaternion_yaw(&mut self, field: &str) -> Result<f64, DecodeError> {
        let x = self.f64(field)?;
        let y = self.f64(field)?;
        let z = self.f64(field)?;
        let w = self.f64(field)?;
        Ok(yaw_from_quaternion(x, y, z, w))
    }
}

/// Yaw (rotation about z) of a unit quaternion; robust to non-normalised input.
#[must_use]
pub fn yaw_from_quaternion(x: f64, y: f64, z: f64, w: f64) -> f64 {
    (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
}

/// `std_msgs/Header`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Header {
    pub seq: u32,
    pub stamp_ns: u64,
    pub frame_id: String,
}

/// `sensor_msgs/LaserScan` (intensities are skipped).
#[derive(Debug, Clone, PartialEq)]
pub struct LaserScan {
    pub header: Header,
    pub angle_min_rad: f32,
    pub angle_max_rad: f32,
    pub angle_increment_rad: f32,
    pub range_min_m: f32,
    pub range_max_m: f32,
    pub ranges_m: Vec<f32>,
}

/// The planar part of `nav_msgs/Odometry`.
#[derive(Debug, Clone, PartialEq)]
pub struct Odometry {
    pub header: Header,
    pub child_frame_id: String,
    pub x_m: f64,
    pub y_m: f64,
    pub yaw_rad: f64,
}

/// The planar part of one `geometry_msgs/TransformStamped`.
#[derive(Debug, Clone, PartialEq)]
pub struct Transform {
    pub header: Header,
    pub child_frame_id: String,
    pub x_m: f64,
    pub y_m: f64,
    pub z_m: f64,
    pub yaw_rad: f64,
}

fn finish<T>(r: &Reader<'_>, value: T) -> Result<T, DecodeError> {
    if r.pos == r.data.len() {
        Ok(value)
    } else {
        Err(r.err(format!("{} trailing bytes", r.data.len() - r.pos)))
    }
}

/// Decodes a `sensor_msgs/LaserScan`.
///
/// # Errors
/// Truncated data, bad lengths or trailing bytes.
pub fn decode_laser_scan(data: &[u8]) -> Result<LaserScan, DecodeError> {
    let mut r = Reader::new(data, "sensor_msgs/LaserScan");
    let header = r.header()?;
    let angle_min_rad = r.f32("angle_min")?;
    let angle_max_rad = r.f32("angle_max")?;
    let angle_increment_rad = r.f32("angle_increment")?;
    let _time_increment = r.f32("time_increment")?;
    let _scan_time = r.f32("scan_time")?;
    let range_min_m = r.f32("range_min")?;
    let range_max_m = r.f32("range_max")?;
    let ranges_m = r.f32_array("ranges")?;
    let n = r.len("intensities", 4)?;
    r.skip(n * 4, "intensities")?;
    let scan = LaserScan {
        header,
        angle_min_rad,
        angle_max_rad,
        angle_increment_rad,
        range_min_m,
        range_max_m,
        ranges_m,
    };
    finish(&r, scan)
}

/// Decodes a `nav_msgs/Odometry`, keeping the planar pose.
///
/// # Errors
/// Truncated data, bad lengths or trailing bytes.
pub fn decode_odometry(data: &[u8]) -> Result<Odometry, DecodeError> {
    let mut r = Reader::new(data, "nav_msgs/Odometry");
    let header = r.header()?;
    let child_frame_id = r.string("child_frame_id")?;
    let x_m = r.f64("pose.position.x")?;
    let y_m = r.f64("pose.position.y")?;
    let _z = r.f64("pose.position.z")?;
    let yaw_rad = r.quaternion_yaw("pose.orientation")?;
    r.skip(36 * 8, "pose.covariance")?;
    r.skip(6 * 8, "twist.twist")?;
    r.skip(36 * 8, "twist.covariance")?;
    finish(
        &r,
        Odometry {
            header,
            child_frame_id,
            x_m,
            y_m,
            yaw_rad,
        },
    )
}

/// Decodes a `tf2_msgs/TFMessage`.
///
/// # Errors
/// Truncated data, bad lengths or trailing bytes.
pub fn decode_tf_message(data: &[u8]) -> Result<Vec<Transform>, DecodeError> {
    let mut r = Reader::new(data, "tf2_msgs/TFMessage");
    // Smallest TransformStamped: header 16 bytes + child string 4 + 7 f64.
    let n = r.len("transforms", 16 + 4 + 56)?;
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let header = r.header()?;
        let child_frame_id = r.string("child_frame_id")?;
        let x_m = r.f64("transform.translation.x")?;
        let y_m = r.f64("transform.translation.y")?;
        let z_m = r.f64("transform.translation.z")?;
        let yaw_rad = r.quaternion_yaw("transform.rotation")?;
        out.push(Transform {
            header,
            child_frame_id,
            x_m,
            y_m,
            z_m,
            yaw_rad,
        });
    }
    finish(&r, out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn put_header(b: &mut Vec<u8>, seq: u32, sec: u32, nsec: u32, frame: &str) {
        b.extend_from_slice(&seq.to_le_bytes());
        b.extend_from_slice(&sec.to_le_bytes());
        b.extend_from_slice(&nsec.to_le_bytes());
        b.extend_from_slice(&u32::try_from(frame.len()).unwrap().to_le_bytes());
        b.extend_from_slice(frame.as_bytes());
    }

    fn laser_bytes() -> Vec<u8> {
        let mut b = Vec::new();
        put_header(&mut b, 7, 976_052_857, 337_530_000, "laser");
        for v in [-1.5f32, 1.5533, 0.01745, 0.0, 0.2, 0.0, 81.9] {
            b.extend_from_slice(&v.to_le_bytes());
        }
        b.extend_from_slice(&3u32.to_le_bytes());
        for v in [1.0f32, 2.5, 81.91] {
            b.extend_from_slice(&v.to_le_bytes());
        }
        b.extend_from_slice(&1u32.to_le_bytes());
        b.extend_from_slice(&0.5f32.to_le_bytes());
        b
    }

    #[test]
    fn laser_scan_decodes_and_rejects_truncation() {
        let b = laser_bytes();
        let s = decode_laser_scan(&b).unwrap();
        assert_eq!(s.header.seq, 7);
        assert_eq!(s.header.stamp_ns, 976_052_857_337_530_000);
        assert_eq!(s.header.frame_id, "laser");
        assert_eq!(s.ranges_m, vec![1.0, 2.5, 81.91]);
        assert!((s.range_max_m - 81.9).abs() < 1e-6);
        for cut in 0..b.len() {
            let e = decode_laser_scan(&b[..cut]).unwrap_err();
            assert_eq!(e.message, "sensor_msgs/LaserScan");
        }
        let mut longer = b.clone();
        longer.push(0);
        assert!(
            decode_laser_scan(&longer)
                .unwrap_err()
                .what
                .contains("trailing")
        );
    }

    #[test]
    fn odometry_yaw_from_quaternion() {
        let mut b = Vec::new();
        put_header(&mut b, 1, 10, 5, "odom");
        b.extend_from_slice(&4u32.to_le_bytes());
        b.extend_from_slice(b"base");
        let yaw = 0.75f64;
        for v in [
            1.0f64,
            -2.0,
            0.0,
            0.0,
            0.0,
            (yaw / 2.0).sin(),
            (yaw / 2.0).cos(),
        ] {
            b.extend_from_slice(&v.to_le_bytes());
        }
        b.extend(std::iter::repeat_n(0u8, (36 + 6 + 36) * 8));
        let o = decode_odometry(&b).unwrap();
        assert_eq!(o.header.stamp_ns, 10_000_000_005);
        assert_eq!(o.child_frame_id, "base");
        assert_eq!((o.x_m, o.y_m), (1.0, -2.0));
        assert!((o.yaw_rad - yaw).abs() < 1e-12);
        assert!(decode_odometry(&b[..b.len() - 1]).is_err());
    }

    #[test]
    fn huge_array_length_is_an_error_not_an_allocation() {
        let mut b = Vec::new();
        b.extend_from_slice(&u32::MAX.to_le_bytes());
        let e = decode_tf_message(&b).unwrap_err();
        assert!(e.what.contains("claims"), "{e}");
    }
}
