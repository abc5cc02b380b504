//! `railwatch convert`: labels from one format to another.

use railwatch::data::Format;

use crate::args::{ConvertArgs, FormatArg};
use crate::progress::Bars;
use crate::Outcome;
use railwatch::core::Progress;

pub fn format(f: FormatArg) -> Format {
    match f {
        FormatArg::Coco => Format::Coco,
        FormatArg::Voc => Format::Voc,
        FormatArg::Yolo => Format::Yolo,
        FormatArg::Cvat => Format::Cvat,
    }
}

pub fn run(a: ConvertArgs, bars: &Bars) -> anyhow::Result<Outcome> {
    super::check_out_file(&a.out, a.overwrite)?;
    if super::absolute(&a.out) == super::absolute(&a.input) {
        crate::usage!(
            "--out {} is the input; choose another path",
            a.out.display()
        );
    }
    let opts = railwatch::data::coco::LoadOptions {
        images_dir: a.images.clone(),
        check_files: false,
    };
    let to = format(a.to);
    let warnings =
        railwatch::data::format::convert(&a.input, a.from.map(format), to, &a.out, &opts)?;
    for w in &warnings {
        bars.message(&format!("warning: {w}"));
    }
    bars.message(&format!("wrote {} labels to {}", to, a.out.display()));
    Ok(Outcome::Ok)
}
