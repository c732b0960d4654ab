"""Applications built on the layers below, each a function a command calls:
`controllers` (controller specs -> controllers), `evaluate`, `validate`, `matrix`,
`benchmark` (with `scorecard` and `leaderboard`), `bench`, `render`; README.md lists every
module."""
