//! Contact forces on the box, grouped by the robot region (or table) that exerts them.

use nalgebra::Vector3;
use serde::Serialize;

/// Where on the robot a collider sits. The designated grasp regions are wrist 3 and the upper
/// arm (docs/CONTRACT.md §2); every other link touching the box is unintended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Region {
    Base,
    UpperArm,
    Wrist3,
    /// Another moving link (body index 1..=6).
    OtherLink(usize),
}

impl Region {
    pub fn of_link(link: &str, body: usize) -> Region {
        match (link, body) {
            (_, 0) => Region::Base,
            ("upper_arm_link", _) => Region::UpperArm,
            ("wrist_3_link", _) | ("flange", _) | ("tool0", _) => Region::Wrist3,
            (_, b) => Region::OtherLink(b),
        }
    }
}

/// Force exerted on the box by one contact group, in the box frame (N).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct ContactForce {
    pub normal: Vector3<f64>,
    pub friction: Vector3<f64>,
    /// Number of active solver contact points.
    pub points: usize,
}

impl ContactForce {
    pub fn total(&self) -> Vector3<f64> {
        self.normal + self.friction
    }
    pub fn in_contact(&self) -> bool {
        self.points > 0
    }
}

/// All contact forces on the box in one physics step.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct BoxContacts {
    pub wrist3: ContactForce,
    pub upper_arm: ContactForce,
    /// Every other robot link and the base (unintended contacts).
    pub other_links: ContactForce,
    pub table: ContactForce,
    /// Any arm link touches the table (unintended).
    pub robot_table: bool,
    /// Bit b set: body b (0 = base … 6 = wrist 3) touches the box outside the designated regions.
    pub other_bodies: u8,
}

impl BoxContacts {
    pub(crate) fn add(&mut self, region: Region, f: &ContactForce) {
        let slot = match region {
            Region::Wrist3 => &mut self.wrist3,
            Region::UpperArm => &mut self.upper_arm,
            Region::Base => {
                self.other_bodies |= 1;
                &mut self.other_links
            }
            Region::OtherLink(b) => {
                self.other_bodies |= 1 << b;
                &mut self.other_links
            }
        };
        slot.normal += f.normal;
        slot.friction += f.friction;
        slot.points += f.points;
    }

    /// A robot–box contact outside the designated regions.
    pub fn unintended_box_contact(&self) -> bool {
        self.other_links.in_contact()
    }
}
