//! The README stays true: its parameter table is the one the code declares, and the
//! scenes it names exist and load.

#[test]
fn readme_parameter_table_matches_the_declarations() {
    let readme =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/README.md")).unwrap();
    let table = softsub::scene::params::markdown_table();
    assert!(
        readme.contains(&table),
        "README.md's parameter table is out of date: replace it with `softsub params`"
    );
}

#[test]
fn every_shipped_scene_loads_and_builds_a_world() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes");
    let mut count = 0;
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "scene") {
            let scene = softsub::scene::load_scene(&path).unwrap_or_else(|e| panic!("{e}"));
            let text = std::fs::read_to_string(&path).unwrap();
            assert!(
                text.contains("<!--"),
                "{}: every shipped scene says what it shows",
                path.display()
            );
            softsub::world::World::from_scene(scene, Default::default())
                .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            count += 1;
        }
    }
    assert!(count >= 5, "only {count} scenes shipped");
}
