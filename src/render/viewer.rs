pub fn view(_a: super::command::ViewArgs) -> anyhow::Result<()> {
    anyhow::bail!("todo")
}
