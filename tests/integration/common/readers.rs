//! Independent readers of the project's file formats, for tests: written from the
//! contract (`shared/spec/scene-format.md`), not from the project's own readers, so a
//! test that reads a file with them checks the writer against the contract.
//!
//! [`parse_sim`] / [`check_sim`] for `.sim` XML, [`check_pdc`] for Maya PDC.

use quick_xml::events::{BytesStart, Event};
use quick_xml::{Reader, XmlVersion};
use softsub::output::frame::{FluidFrame, FrameRecord};

// ---------------------------------------------------------------- independent .sim reader

/// name, UniformScale, Position, Rotation, Filename
pub type ObjectRead = (String, f64, Vec<f64>, Vec<f64>, String);

#[derive(Debug, Default)]
pub struct SimRead {
    pub decl_seen: bool,
    pub number: u32,
    pub time: f64,
    pub objects: Vec<ObjectRead>,
    /// name, ParticleNumber, coordinates
    pub fluids: Vec<(String, usize, Vec<f32>)>,
}

pub fn attrs(e: &BytesStart) -> Vec<(String, String)> {
    e.attributes()
        .map(|a| {
            let a = a.unwrap();
            (
                a.key.as_ref().to_string(),
                a.normalized_value(XmlVersion::Implicit1_0)
                    .unwrap()
                    .into_owned(),
            )
        })
        .collect()
}

pub fn attr<'a>(list: &'a [(String, String)], key: &str) -> &'a str {
    list.iter()
        .find(|(k, _)| k == key)
        .map(|(_, v)| v.as_str())
        .unwrap_or_else(|| panic!("missing attribute {key} in {list:?}"))
}

pub fn numbers(s: &str) -> Vec<f64> {
    s.split_whitespace().map(|t| t.parse().unwrap()).collect()
}

pub fn parse_sim(text: &str) -> SimRead {
    let mut reader = Reader::from_str(text);
    let mut out = SimRead::default();
    let mut path: Vec<String> = Vec::new();
    let mut particles = String::new();
    loop {
        match reader.read_event().unwrap() {
            Event::Decl(d) => {
                assert!(path.is_empty());
                assert_eq!(&*d.version().unwrap(), "1.0");
                out.decl_seen = true;
            }
            Event::Start(e) => {
                let name = e.name().as_ref().to_string();
                let a = attrs(&e);
                match (name.as_str(), path.len()) {
                    ("Frame", 0) => {
                        assert_eq!(a.len(), 2, "{a:?}");
                        out.number = attr(&a, "Number").parse().unwrap();
                        out.time = attr(&a, "Time").parse().unwrap();
                    }
                    ("Fluid", 1) => {
                        assert_eq!(a.len(), 2, "{a:?}");
                        out.fluids.push((
                            attr(&a, "Name").to_string(),
                            attr(&a, "ParticleNumber").parse().unwrap(),
                            Vec::new(),
                        ));
                    }
                    ("Particles", 2) => particles.clear(),
                    other => panic!("unexpected start {other:?}"),
                }
                path.push(name);
            }
            Event::Empty(e) => {
                let name = e.name().as_ref().to_string();
                let a = attrs(&e);
                match (name.as_str(), path.len()) {
                    ("Object", 1) => {
                        assert_eq!(a.len(), 5, "{a:?}");
                        out.objects.push((
                            attr(&a, "Name").to_string(),
                            attr(&a, "UniformScale").parse().unwrap(),
                            numbers(attr(&a, "Position")),
                            numbers(attr(&a, "Rotation")),
                            attr(&a, "Filename").to_string(),
                        ));
                    }
                    // An empty fluid may be written either way.
                    ("Particles", 2) => out.fluids.last_mut().unwrap().2.clear(),
                    other => panic!("unexpected empty element {other:?}"),
                }
            }
            Event::Text(t) => {
                if path.last().map(String::as_str) == Some("Particles") {
                    particles.push_str(&t.xml10_content());
                } else {
                    assert!(t.xml10_content().trim().is_empty(), "stray text {t:?}");
                }
            }
            Event::End(e) => {
                let name = e.name().as_ref().to_string();
                assert_eq!(path.pop().as_deref(), Some(name.as_str()));
                if name == "Particles" {
                    let coords = particles
                        .split_whitespace()
                        .map(|t| t.parse::<f32>().unwrap())
                        .collect();
                    out.fluids.last_mut().unwrap().2 = coords;
                }
            }
            Event::Eof => break,
            other => panic!("unexpected event {other:?}"),
        }
    }
    assert!(path.is_empty());
    out
}

pub fn check_sim(text: &str, expected: &FrameRecord) {
    let read = parse_sim(text);
    assert!(read.decl_seen, "no XML declaration");
    assert!(text.starts_with("<?xml version=\"1.0\" encoding=\"UTF-8\"?>"));
    assert_eq!(read.number, expected.number);
    assert_eq!(read.time.to_bits(), expected.time.to_bits());
    assert_eq!(read.objects.len(), expected.objects.len());
    for (r, o) in read.objects.iter().zip(&expected.objects) {
        assert_eq!(r.0, o.name);
        assert_eq!(r.1, o.uniform_scale);
        assert_eq!(r.2, o.position.to_vec());
        assert_eq!(r.3, o.rotation.to_vec());
        assert_eq!(r.4, o.filename);
    }
    assert_eq!(read.fluids.len(), expected.fluids.len());
    for (r, f) in read.fluids.iter().zip(&expected.fluids) {
        assert_eq!(r.0, f.name);
        assert_eq!(r.1, f.positions.len());
        assert_eq!(r.2.len(), 3 * f.positions.len());
        for (k, p) in f.positions.iter().enumerate() {
            for (c, v) in p.iter().enumerate() {
                assert_eq!(
                    r.2[3 * k + c].to_bits(),
                    v.to_bits(),
                    "fluid {} particle {k} coordinate {c}",
                    f.name
                );
            }
        }
    }
}

// ---------------------------------------------------------------- independent .pdc reader

pub struct Bytes<'a>(&'a [u8]);

impl Bytes<'_> {
    fn take(&mut self, n: usize) -> &[u8] {
        assert!(self.0.len() >= n, "file too short");
        let (a, b) = self.0.split_at(n);
        self.0 = b;
        a
    }
    fn int(&mut self) -> i32 {
        i32::from_be_bytes(self.take(4).try_into().unwrap())
    }
    fn double(&mut self) -> f64 {
        f64::from_be_bytes(self.take(8).try_into().unwrap())
    }
}

pub fn check_pdc(bytes: &[u8], f: &FluidFrame) {
    let n = f.positions.len();
    let mut b = Bytes(bytes);
    assert_eq!(b.take(4), b"PDC ");
    assert_eq!(b.int(), 1, "format version");
    assert_eq!(b.int(), 1, "byte-order flag");
    assert_eq!(b.int(), 0, "extra 1");
    assert_eq!(b.int(), 0, "extra 2");
    assert_eq!(b.int(), n as i32, "particle count");
    assert_eq!(b.int(), 3, "attribute count");
    for (name, code) in [("position", 5), ("velocity", 5), ("particleId", 3)] {
        let len = b.int();
        assert_eq!(len as usize, name.len());
        assert_eq!(b.take(len as usize), name.as_bytes());
        assert_eq!(b.int(), code, "type code of {name}");
        match name {
            "particleId" => {
                for k in 0..n {
                    assert_eq!(b.double(), (f.first_id as usize + k) as f64);
                }
            }
            _ => {
                let src = if name == "position" {
                    &f.positions
                } else {
                    &f.velocities
                };
                for v in src {
                    for &c in v {
                        assert_eq!(b.double().to_bits(), f64::from(c).to_bits(), "{name}");
                    }
                }
            }
        }
    }
    assert!(b.0.is_empty(), "{} trailing bytes", b.0.len());
}
