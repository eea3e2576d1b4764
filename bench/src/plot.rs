//! Charts for the benchmark reports, rendered to SVG strings.
//!
//! Plain data in, an SVG document out: no file I/O, no fonts read from the system (text is
//! written as SVG `<text>` elements for the viewer to lay out), and the same input always
//! gives the same bytes. Built on `plotters`' SVG backend.
//!
//! - [`line_chart`]: series of `(x, y)` points, solid or dashed, optional log axes and
//!   horizontal reference lines.
//! - [`stacked_panels`]: several line charts stacked vertically on one shared x axis
//!   (positions with references against time for the three actuators, MPC and PID overlaid).
//! - [`heat_map`]: a value per cell of a category grid (deadline-miss rate over MPC horizon ×
//!   controller rate, compute p99.9 / budget), with a colour legend bar.
//! - [`percentile_curves`] / [`percentile_plot`]: HdrHistogram-style percentile distributions
//!   on the `1/(1-q)` axis; [`percentile_points`] samples a histogram for them.
//!
//! Bad data never reaches the picture: non-finite values, and non-positive values on a log
//! axis, are skipped (a line is broken where such a point was), so no `NaN` or `inf` is ever
//! printed. Empty or single-valued data get a padded range instead of an error. Labels have
//! control characters replaced and are shortened with `…` when they cannot fit.

use plotters::coord::Shift;
use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint};
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

/// Why a chart could not be drawn.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// Width or height outside [`MIN_WIDTH`]`..=`[`MAX_SIZE`] × [`MIN_HEIGHT`]`..=`[`MAX_SIZE`],
    /// or too small for what the chart must hold (its title, legend rows and axes; at least
    /// 2 px per heat map cell).
    #[error(
        "image size {width}x{height}: outside {MIN_WIDTH}..={MAX_SIZE} x {MIN_HEIGHT}..={MAX_SIZE}, or too small for the chart's title, legend and axes"
    )]
    Size {
        /// Requested width, px.
        width: u32,
        /// Requested height, px (for [`stacked_panels`], the panel height).
        height: u32,
    },
    /// [`stacked_panels`] was given no panel.
    #[error("no panels to stack")]
    NoPanels,
    /// A heat map's `values` do not match its categories.
    #[error("heat map shape: {0}")]
    Shape(String),
    /// A colour scale that cannot map values.
    #[error("colour scale: {0}")]
    Scale(String),
    /// The data's range does not fit in an `f64` (e.g. from `-1e308` to `1e308`).
    #[error("data range too large to draw")]
    Range,
    /// The drawing backend failed.
    #[error("drawing failed: {0}")]
    Drawing(String),
}

/// Smallest width accepted, px.
pub const MIN_WIDTH: u32 = 160;
/// Smallest height (or panel height) accepted, px.
pub const MIN_HEIGHT: u32 = 60;
/// Largest width or height accepted, px.
pub const MAX_SIZE: u32 = 16_384;

/// The series colours, indexed by [`Series::colour`] (modulo the length): the Okabe–Ito
/// colour-blind-safe set, yellow swapped for brown since it is unreadable on white.
pub const PALETTE: [(u8, u8, u8); 8] = [
    (0x00, 0x72, 0xB2), // blue
    (0xD5, 0x5E, 0x00), // vermillion
    (0x00, 0x9E, 0x73), // bluish green
    (0xCC, 0x79, 0xA7), // reddish purple
    (0xE6, 0x9F, 0x00), // orange
    (0x56, 0xB4, 0xE9), // sky blue
    (0x00, 0x00, 0x00), // black
    (0x8C, 0x56, 0x4B), // brown
];

/// How a series' line is drawn.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum LineStyle {
    /// A continuous line.
    #[default]
    Solid,
    /// A dashed line (e.g. the reference a controller tracks).
    Dashed,
}

/// One curve of a [`LinePlot`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Series {
    /// Legend text.
    pub label: String,
    /// `(x, y)` points in drawing order. Non-finite points (and non-positive ones on a log
    /// axis) are skipped and break the line; a point with no valid neighbour is drawn as a dot.
    pub points: Vec<(f64, f64)>,
    /// Solid or dashed.
    pub style: LineStyle,
    /// Index into [`PALETTE`] (taken modulo its length).
    pub colour: usize,
}

impl Series {
    /// A solid series in palette colour 0.
    pub fn new(label: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self {
            label: label.into(),
            points,
            style: LineStyle::Solid,
            colour: 0,
        }
    }

    /// The same series in another line style.
    pub fn with_style(mut self, style: LineStyle) -> Self {
        self.style = style;
        self
    }

    /// The same series in another palette colour.
    pub fn with_colour(mut self, colour: usize) -> Self {
        self.colour = colour;
        self
    }
}

/// A line chart: the input of [`line_chart`], and one panel of [`stacked_panels`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LinePlot {
    /// Title above the chart (the panel caption in [`stacked_panels`]); may be empty.
    pub title: String,
    /// x-axis description.
    pub x_label: String,
    /// y-axis description.
    pub y_label: String,
    /// The curves; the legend lists them in this order.
    pub series: Vec<Series>,
    /// Logarithmic x axis.
    pub log_x: bool,
    /// Logarithmic y axis.
    pub log_y: bool,
    /// Horizontal lines `(label, y)` across the chart, e.g. `("budget", 1.0)`; they are kept
    /// inside the y range. Non-finite values (non-positive on a log axis) are skipped.
    pub reference_lines: Vec<(String, f64)>,
}

/// A heat map: one coloured cell per `(x category, y category)`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct HeatMap {
    /// Title above the map; may be empty.
    pub title: String,
    /// x-axis description.
    pub x_label: String,
    /// y-axis description.
    pub y_label: String,
    /// Column names, left to right.
    pub x_categories: Vec<String>,
    /// Row names, bottom to top (the first row is drawn at the bottom, as on a y axis).
    pub y_categories: Vec<String>,
    /// `values[y][x]`: one row per y category, one value per x category. `None` (or a
    /// non-finite value) means no data: the cell is drawn grey and hatched.
    pub values: Vec<Vec<Option<f64>>>,
    /// Text printed in each cell, indexed like `values`; may be empty or shorter (no text).
    pub cell_text: Vec<Vec<String>>,
    /// Description of the colour legend bar (e.g. "miss rate").
    pub legend_label: String,
    /// Mapping of values to colours.
    pub scale: ColourScale,
}

/// Maps values onto a sequential colour map (viridis: dark purple at `min`, yellow at
/// `max`).
///
/// Values outside `[min, max]` take the colour of the nearer end. On a log scale (`log`),
/// `min` must be positive, and every value at or below `min`, including zero and negative
/// values, takes the `min` colour: a miss rate of exactly 0 is drawn like the smallest rate
/// shown, and its cell text can say "0".
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ColourScale {
    /// Value at the bottom of the colour map.
    pub min: f64,
    /// Value at the top of the colour map.
    pub max: f64,
    /// Logarithmic mapping (`min > 0` required).
    pub log: bool,
}

impl Default for ColourScale {
    fn default() -> Self {
        Self {
            min: 0.0,
            max: 1.0,
            log: false,
        }
    }
}

impl ColourScale {
    /// A scale spanning the finite values given (positive ones only when `log`), or the
    /// default `[0, 1]` (`[0.1, 1]` when `log`) when there are none.
    pub fn from_values(values: impl IntoIterator<Item = f64>, log: bool) -> Self {
        let extent = extent(
            values
                .into_iter()
                .filter(|v| v.is_finite() && (!log || *v > 0.0)),
        );
        match extent {
            Some((min, max)) => Self { min, max, log },
            None if log => Self {
                min: 0.1,
                max: 1.0,
                log,
            },
            None => Self::default(),
        }
    }

    /// The colour `value` is drawn in, as RGB; `None` for a non-finite value (a no-data cell)
    /// or a scale [`heat_map`] rejects.
    pub fn colour_of(&self, value: f64) -> Option<(u8, u8, u8)> {
        let (lo, hi) = self.bounds().ok()?;
        self.position(value, lo, hi).map(viridis)
    }

    /// The scale's ends in mapping space (log10 for a log scale), padded when equal.
    fn bounds(&self) -> Result<(f64, f64), PlotError> {
        if !self.min.is_finite() || !self.max.is_finite() {
            return Err(PlotError::Scale("min and max must be finite".into()));
        }
        if self.min > self.max {
            return Err(PlotError::Scale(format!(
                "min {} is above max {}",
                self.min, self.max
            )));
        }
        if self.log && self.min <= 0.0 {
            return Err(PlotError::Scale(format!(
                "a log scale needs min > 0, got {}",
                self.min
            )));
        }
        let (lo, hi) = if self.log {
            (self.min.log10(), self.max.log10())
        } else {
            (self.min, self.max)
        };
        pad_range(lo, hi, self.log, 0.0)
    }

    /// Position of `value` along the colour map, 0..=1.
    fn position(&self, value: f64, lo: f64, hi: f64) -> Option<f64> {
        if !value.is_finite() {
            return None;
        }
        let v = if self.log {
            // Zero and negative values sit at the bottom (documented on the type).
            if value <= self.min {
                return Some(0.0);
            }
            value.log10()
        } else {
            value
        };
        Some(((v - lo) / (hi - lo)).clamp(0.0, 1.0))
    }
}

/// One distribution of [`percentile_curves`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PercentileCurve {
    /// Legend text.
    pub label: String,
    /// `(quantile, value)` points, quantile in `[0, 1)`, ascending. Points with a quantile
    /// outside `[0, 1)` (it has no place on the `1/(1-q)` axis), a non-finite value or, on a
    /// log y axis, a non-positive value are skipped.
    pub points: Vec<(f64, f64)>,
}

/// A percentile distribution chart with reference lines: the input of [`percentile_plot`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PercentilePlot {
    /// Title above the chart; may be empty.
    pub title: String,
    /// y-axis description (e.g. "round trip (µs)").
    pub y_label: String,
    /// The distributions, each in the next palette colour.
    pub curves: Vec<PercentileCurve>,
    /// Logarithmic y axis.
    pub log_y: bool,
    /// Horizontal lines `(label, value)`, e.g. a deadline.
    pub reference_lines: Vec<(String, f64)>,
}

/// Renders a line chart of `width` × `height` px: title on top, legend (series labels) below
/// the axes, so it never covers data.
pub fn line_chart(plot: &LinePlot, width: u32, height: u32) -> Result<String, PlotError> {
    single_panel(plot, width, height, |plot_w| {
        data_axis(
            plot.series
                .iter()
                .flat_map(|s| s.points.iter().map(|p| p.0)),
            plot.log_x,
            &plot.x_label,
            Orient::Horizontal(plot_w),
            false,
        )
    })
}

/// One panel with a title above and a legend below, its x axis made by `x_axis` from the
/// approximate plot width.
fn single_panel(
    plot: &LinePlot,
    width: u32,
    height: u32,
    x_axis: impl FnOnce(u32) -> Result<Axis, PlotError>,
) -> Result<String, PlotError> {
    check_size(width, height)?;
    let entries = legend_entries(std::slice::from_ref(plot));
    let legend_h = legend_height(&entries, width);
    let title_h = title_height(&plot.title);
    // Title and legend (many long labels wrap into rows) must leave room for the axes.
    let chart_h = height
        .checked_sub(title_h + legend_h)
        .filter(|h| *h >= 100)
        .ok_or(PlotError::Size { width, height })?;
    let x = x_axis(approx_plot_width(width))?;
    let y = y_axis_for(std::slice::from_ref(plot), chart_h - 60)?;
    let panel = Panel::from_plot(plot, x, y, String::new());
    let layout = PanelLayout {
        y_area: panel.y_area_width(),
        right: right_margin(&panel.x),
        x_area: X_AREA,
        show_x: true,
    };
    render(width, height, |root| {
        let (top, rest) = root.split_vertically(title_h);
        draw_title(&top, &plot.title, width)?;
        let (chart, legend) = rest.split_vertically(chart_h);
        draw_panel(&chart, &panel, &layout)?;
        draw_legend(&legend, &entries)
    })
}

/// Renders `panels` stacked vertically on one shared x axis, `width` px wide, each panel
/// `panel_height` px high, with `title` on top and one legend (the distinct series of all
/// panels) at the bottom.
///
/// Each panel keeps its own y axis, caption (its `title`) and reference lines; the x range
/// covers all panels' data, the x axis (linear or log as the first panel's `log_x` says)
/// is labelled under the last panel only, with the last non-empty `x_label`. The image is
/// `width` × (title + panels × `panel_height` + x axis + legend) px; read the size from the
/// SVG root.
pub fn stacked_panels(
    title: &str,
    panels: &[LinePlot],
    width: u32,
    panel_height: u32,
) -> Result<String, PlotError> {
    check_size(width, panel_height)?;
    let first = panels.first().ok_or(PlotError::NoPanels)?;
    let log_x = first.log_x;
    let x_label = panels
        .iter()
        .rev()
        .map(|p| p.x_label.as_str())
        .find(|l| !l.trim().is_empty())
        .unwrap_or("");
    let entries = legend_entries(panels);
    let legend_h = legend_height(&entries, width);
    let title_h = title_height(title);
    let plot_h = panel_height.saturating_sub(PANEL_CAPTION + 10).max(20);
    let x = data_axis(
        panels
            .iter()
            .flat_map(|p| p.series.iter().flat_map(|s| s.points.iter().map(|q| q.0))),
        log_x,
        x_label,
        Orient::Horizontal(approx_plot_width(width)),
        false,
    )?;
    let mut built = Vec::with_capacity(panels.len());
    for plot in panels {
        let mut plot = plot.clone();
        plot.log_x = log_x;
        let y = y_axis_for(std::slice::from_ref(&plot), plot_h)?;
        built.push(Panel::from_plot(&plot, x.clone(), y, plot.title.clone()));
    }
    // One y-label width for all panels, so their plotting areas line up.
    let y_area = built.iter().map(Panel::y_area_width).max().unwrap_or(40);
    let height = u32::try_from(built.len())
        .ok()
        .and_then(|n| n.checked_mul(panel_height))
        .and_then(|h| h.checked_add(title_h + X_AREA + legend_h))
        .filter(|h| *h <= MAX_SIZE)
        .ok_or(PlotError::Size {
            width,
            height: panel_height,
        })?;
    render(width, height, |root| {
        let (top, mut rest) = root.split_vertically(title_h);
        draw_title(&top, title, width)?;
        let last = built.len() - 1;
        for (i, panel) in built.iter().enumerate() {
            let h = if i == last {
                panel_height + X_AREA
            } else {
                panel_height
            };
            let (area, below) = rest.split_vertically(h);
            rest = below;
            let layout = PanelLayout {
                y_area,
                right: right_margin(&x),
                x_area: if i == last { X_AREA } else { 0 },
                show_x: i == last,
            };
            draw_panel(&area, panel, &layout)?;
        }
        draw_legend(&rest, &entries)
    })
}

/// Renders a heat map of `width` × `height` px: one filled `<rect>` per cell with data, a
/// grey hatched one per cell without, the categories along the axes, and a colour legend bar
/// (with the scale's ticks and `legend_label`) on the right.
///
/// Errors if there are no categories, `values` is not one row of `x_categories.len()` per
/// y category, or the scale is invalid (non-finite, `min > max`, log with `min <= 0`).
pub fn heat_map(map: &HeatMap, width: u32, height: u32) -> Result<String, PlotError> {
    check_size(width, height)?;
    let nx = map.x_categories.len();
    let ny = map.y_categories.len();
    if nx == 0 || ny == 0 {
        return Err(PlotError::Shape("no x or no y categories".into()));
    }
    if map.values.len() != ny {
        return Err(PlotError::Shape(format!(
            "{} rows of values for {} y categories",
            map.values.len(),
            ny
        )));
    }
    if let Some((y, row)) = map.values.iter().enumerate().find(|(_, r)| r.len() != nx) {
        return Err(PlotError::Shape(format!(
            "row {y} has {} values for {nx} x categories",
            row.len()
        )));
    }
    let (lo, hi) = map.scale.bounds()?;
    let any_missing = map
        .values
        .iter()
        .flatten()
        .any(|v| !v.is_some_and(f64::is_finite));

    // Legend bar on the right: bar, tick labels, rotated description.
    let title_h = title_height(&map.title);
    let bar_len = height.saturating_sub(title_h + 110).max(20);
    let legend_ticks = axis_ticks(lo, hi, map.scale.log, Orient::Vertical(bar_len));
    let tick_w = legend_ticks
        .major
        .iter()
        .map(|(_, l)| text_width(l, LABEL_PX))
        .max()
        .unwrap_or(0);
    let legend_w = 14 + LEGEND_BAR + 6 + tick_w + 8 + desc_room(&map.legend_label) + 8;

    // Left: y categories and the y description; bottom: x categories and the x description.
    let y_cat: Vec<String> = map
        .y_categories
        .iter()
        .map(|c| fit_text(c, LABEL_PX, width / 4))
        .collect();
    let y_cat_w = y_cat
        .iter()
        .map(|c| text_width(c, LABEL_PX))
        .max()
        .unwrap_or(0);
    let left = 8 + desc_room(&map.y_label) + y_cat_w + 8;
    // At least 2 px per cell, or the image is too small for its labels and legend.
    let too_small = PlotError::Size { width, height };
    let plot_w = width
        .checked_sub(left + legend_w + 10)
        .filter(|w| *w as usize >= 2 * nx)
        .ok_or(too_small)?;
    let cell_w = f64::from(plot_w) / nx as f64;
    let x_cat_max = map
        .x_categories
        .iter()
        .map(|c| text_width(&sanitize(c), LABEL_PX))
        .max()
        .unwrap_or(0);
    // Category names wider than their column are written vertically.
    let rotate_x = f64::from(x_cat_max + 6) > cell_w;
    let x_cat_room = if rotate_x {
        x_cat_max.min(height / 4)
    } else {
        text_height(LABEL_PX)
    };
    let x_cat: Vec<String> = map
        .x_categories
        .iter()
        .map(|c| {
            if rotate_x {
                fit_text(c, LABEL_PX, x_cat_room)
            } else {
                sanitize(c)
            }
        })
        .collect();
    let bottom = 8 + x_cat_room + 6 + desc_room(&map.x_label) + 6;
    let plot_h = height
        .checked_sub(title_h + bottom + 10)
        .filter(|h| *h as usize >= 2 * ny)
        .ok_or(PlotError::Size { width, height })?;
    let cell_h = f64::from(plot_h) / ny as f64;

    render(width, height, |root| {
        let (top, _) = root.split_vertically(title_h);
        draw_title(&top, &map.title, width)?;
        let px = to_i32(left);
        let py = to_i32(title_h + 10);
        let col = |i: usize| px + (i as f64 * cell_w).round() as i32;
        let row_top = |j: usize| py + to_i32(plot_h) - ((j + 1) as f64 * cell_h).round() as i32;
        let row_bottom = |j: usize| py + to_i32(plot_h) - (j as f64 * cell_h).round() as i32;
        for (j, row) in map.values.iter().enumerate() {
            for (i, value) in row.iter().enumerate() {
                // One pixel of white between cells keeps neighbours of equal colour apart.
                let (x0, x1) = (col(i), col(i + 1) - 1);
                let (y0, y1) = (row_top(j) + 1, row_bottom(j));
                let colour = value
                    .and_then(|v| map.scale.position(v, lo, hi))
                    .map(viridis);
                match colour {
                    Some(c) => fill_rect(root, (x0, y0), (x1, y1), rgb(c))?,
                    None => hatched_rect(root, (x0, y0), (x1, y1))?,
                }
                let text = map
                    .cell_text
                    .get(j)
                    .and_then(|r| r.get(i))
                    .map(String::as_str)
                    .unwrap_or("");
                draw_cell_text(root, text, (x0, y0), (x1, y1), colour)?;
            }
        }
        let label = text_style(LABEL_PX, BLACK);
        for (i, c) in x_cat.iter().enumerate() {
            let cx = (col(i) + col(i + 1) - 1) / 2;
            let y = py + to_i32(plot_h) + 6;
            if rotate_x {
                let style = label
                    .transform(FontTransform::Rotate270)
                    .pos(Pos::new(HPos::Right, VPos::Center));
                root.draw_text(c, &style, (cx, y)).map_err(drawing)?;
            } else {
                let style = label.pos(Pos::new(HPos::Center, VPos::Top));
                root.draw_text(c, &style, (cx, y)).map_err(drawing)?;
            }
        }
        for (j, c) in y_cat.iter().enumerate() {
            let cy = (row_top(j) + 1 + row_bottom(j)) / 2;
            let style = label.pos(Pos::new(HPos::Right, VPos::Center));
            root.draw_text(c, &style, (px - 8, cy)).map_err(drawing)?;
        }
        let desc = text_style(DESC_PX, BLACK);
        let x_desc = fit_text(&map.x_label, DESC_PX, plot_w);
        let style = desc.pos(Pos::new(HPos::Center, VPos::Bottom));
        root.draw_text(
            &x_desc,
            &style,
            (px + to_i32(plot_w) / 2, to_i32(height) - 6),
        )
        .map_err(drawing)?;
        let y_desc = fit_text(&map.y_label, DESC_PX, plot_h);
        let style = desc
            .transform(FontTransform::Rotate270)
            .pos(Pos::new(HPos::Center, VPos::Top));
        root.draw_text(&y_desc, &style, (8, py + to_i32(plot_h) / 2))
            .map_err(drawing)?;

        // Colour legend bar, as tall as the plot minus room for the no-data swatch.
        let bx = px + to_i32(plot_w) + 14;
        let swatch = if any_missing { 30 } else { 0 };
        let bar_h = to_i32(plot_h).saturating_sub(swatch).max(10);
        let strips = bar_h.clamp(1, 64);
        for s in 0..strips {
            let y0 = py + bar_h - (s + 1) * bar_h / strips;
            let y1 = py + bar_h - s * bar_h / strips;
            let t = (f64::from(s) + 0.5) / f64::from(strips);
            fill_rect(
                root,
                (bx, y0),
                (bx + to_i32(LEGEND_BAR), y1),
                rgb(viridis(t)),
            )?;
        }
        root.draw(&Rectangle::new(
            [(bx, py), (bx + to_i32(LEGEND_BAR), py + bar_h)],
            BLACK.stroke_width(1),
        ))
        .map_err(drawing)?;
        let tick_style = label.pos(Pos::new(HPos::Left, VPos::Center));
        for (v, text) in &legend_ticks.major {
            let t = (v - lo) / (hi - lo);
            let y = py + bar_h - (t * f64::from(bar_h)).round() as i32;
            let x = bx + to_i32(LEGEND_BAR);
            root.draw(&PathElement::new(vec![(x, y), (x + 4, y)], BLACK))
                .map_err(drawing)?;
            root.draw_text(text, &tick_style, (x + 6, y))
                .map_err(drawing)?;
        }
        let legend_desc = fit_text(&map.legend_label, DESC_PX, to_u32(bar_h));
        let style = desc
            .transform(FontTransform::Rotate90)
            .pos(Pos::new(HPos::Center, VPos::Top));
        root.draw_text(&legend_desc, &style, (to_i32(width) - 8, py + bar_h / 2))
            .map_err(drawing)?;
        if any_missing {
            let y0 = py + bar_h + 12;
            hatched_rect(root, (bx, y0), (bx + to_i32(LEGEND_BAR), y0 + 14))?;
            let style = label.pos(Pos::new(HPos::Left, VPos::Center));
            root.draw_text("no data", &style, (bx + to_i32(LEGEND_BAR) + 6, y0 + 7))
                .map_err(drawing)?;
        }
        Ok(())
    })
}

/// Renders HdrHistogram-style percentile distributions of `width` × `height` px: x is the
/// percentile on the `1/(1-q)` log axis (ticks 50%, 90%, 99%, 99.9%, …, up to the decade
/// after the largest quantile given), y the value (log when `log_y`), one curve per
/// distribution with a legend below. Shorthand for [`percentile_plot`] without reference
/// lines.
pub fn percentile_curves(
    title: &str,
    y_label: &str,
    curves: &[PercentileCurve],
    log_y: bool,
    width: u32,
    height: u32,
) -> Result<String, PlotError> {
    let plot = PercentilePlot {
        title: title.to_owned(),
        y_label: y_label.to_owned(),
        curves: curves.to_vec(),
        log_y,
        reference_lines: Vec::new(),
    };
    percentile_plot(&plot, width, height)
}

/// Renders a [`PercentilePlot`]: [`percentile_curves`] plus horizontal reference lines.
pub fn percentile_plot(
    plot: &PercentilePlot,
    width: u32,
    height: u32,
) -> Result<String, PlotError> {
    // As a line chart with x = -log10(1 - q): 0 at q = 0, 1 at 90%, 2 at 99%, ...
    let line = LinePlot {
        title: plot.title.clone(),
        x_label: "percentile".into(),
        y_label: plot.y_label.clone(),
        series: plot
            .curves
            .iter()
            .enumerate()
            .map(|(i, c)| Series {
                label: c.label.clone(),
                points: c
                    .points
                    .iter()
                    .filter(|(q, _)| (0.0..1.0).contains(q))
                    .map(|&(q, v)| (-(1.0 - q).log10(), v))
                    .collect(),
                style: LineStyle::Solid,
                colour: i,
            })
            .collect(),
        log_x: false,
        log_y: plot.log_y,
        reference_lines: plot.reference_lines.clone(),
    };
    let log_y = plot.log_y;
    single_panel(&line, width, height, |plot_w| {
        let x_max = line
            .series
            .iter()
            .flat_map(|s| s.points.iter())
            .filter(|p| transform(p.1, log_y).is_some())
            .map(|p| p.0)
            .fold(0.0_f64, f64::max);
        Ok(percentile_axis(x_max, plot_w))
    })
}

/// Samples `h` into `(quantile, value × value_scale)` points for [`PercentileCurve::points`]:
/// the histogram's quantile iteration (5 steps per halving of `1 - q`, as HdrHistogram's
/// percentile output), then the maximum as the last point.
///
/// The maximum is placed at quantile `1 - 1/n` (n = number of samples), where the largest
/// sample's share of the distribution begins: quantile 1 itself is infinitely far out on
/// the `1/(1-q)` axis. Iteration points at or beyond that quantile are dropped (they all
/// repeat the maximum). An empty histogram gives no points.
pub fn percentile_points(h: &hdrhistogram::Histogram<u64>, value_scale: f64) -> Vec<(f64, f64)> {
    let n = h.len();
    if n == 0 {
        return Vec::new();
    }
    let q_max = 1.0 - 1.0 / n as f64;
    let mut points: Vec<(f64, f64)> = h
        .iter_quantiles(5)
        .map(|it| {
            (
                it.quantile_iterated_to(),
                it.value_iterated_to() as f64 * value_scale,
            )
        })
        .filter(|(q, _)| *q < q_max)
        .collect();
    points.push((q_max, h.max() as f64 * value_scale));
    points
}

// ---------------------------------------------------------------------------------------
// Layout constants and text measurement.

/// Font sizes, px as written in the SVG.
const TITLE_PX: f64 = 16.0;
const CAPTION_PX: f64 = 14.0;
const DESC_PX: f64 = 14.0;
const LABEL_PX: f64 = 12.0;
/// Height of the x label area: tick labels plus the axis description.
const X_AREA: u32 = 44;
/// Height taken by a panel caption in [`stacked_panels`].
const PANEL_CAPTION: u32 = 22;
/// Width of the heat map's colour bar.
const LEGEND_BAR: u32 = 18;
/// Legend layout.
const LEGEND_SAMPLE: u32 = 28;
const LEGEND_ROW: u32 = 20;

fn check_size(width: u32, height: u32) -> Result<(), PlotError> {
    if (MIN_WIDTH..=MAX_SIZE).contains(&width) && (MIN_HEIGHT..=MAX_SIZE).contains(&height) {
        Ok(())
    } else {
        Err(PlotError::Size { width, height })
    }
}

fn drawing<E: std::fmt::Display>(e: E) -> PlotError {
    PlotError::Drawing(e.to_string())
}

fn to_i32(v: u32) -> i32 {
    i32::try_from(v).unwrap_or(i32::MAX)
}

fn to_u32(v: i32) -> u32 {
    u32::try_from(v).unwrap_or(0)
}

/// A text style whose SVG `font-size` is `px` (plotters writes its size divided by 1.24).
fn text_style(px: f64, colour: RGBColor) -> TextStyle<'static> {
    // For the sizes used here (whole px up to 12, 14, 16) this divides back exactly.
    let size = px * 1.24;
    TextStyle {
        font: ("sans-serif", size).into_font(),
        color: colour.to_backend_color(),
        pos: Pos::default(),
    }
}

/// Estimated width of `text` in a sans-serif font of `px`: the viewer lays text out, so
/// this only has to be generous enough that neighbours do not collide.
fn text_width(text: &str, px: f64) -> u32 {
    (text.chars().count() as f64 * px * 0.6).ceil() as u32
}

fn text_height(px: f64) -> u32 {
    (px * 1.3).ceil() as u32
}

/// Room a rotated axis description takes across its axis (none when empty).
fn desc_room(desc: &str) -> u32 {
    if desc.trim().is_empty() {
        0
    } else {
        text_height(DESC_PX)
    }
}

/// `text` with control characters (not allowed in XML, or breaking the layout) replaced
/// by spaces.
fn sanitize(text: &str) -> String {
    text.chars()
        .map(|c| if c.is_control() { ' ' } else { c })
        .collect()
}

/// `text` sanitized and, if wider than `max_w` px, cut and ended with "…".
fn fit_text(text: &str, px: f64, max_w: u32) -> String {
    let clean = sanitize(text);
    if text_width(&clean, px) <= max_w {
        return clean;
    }
    let keep = ((f64::from(max_w) / (px * 0.6)).floor() as usize).saturating_sub(1);
    let mut out: String = clean.chars().take(keep).collect();
    out.push('…');
    out
}

fn title_height(title: &str) -> u32 {
    if title.trim().is_empty() {
        8
    } else {
        text_height(TITLE_PX) + 12
    }
}

/// Plot width before the y label area is known, for choosing the number of x ticks.
fn approx_plot_width(width: u32) -> u32 {
    width.saturating_sub(110).max(40)
}

fn rgb((r, g, b): (u8, u8, u8)) -> RGBColor {
    RGBColor(r, g, b)
}

fn palette(i: usize) -> RGBColor {
    rgb(PALETTE[i % PALETTE.len()])
}

/// Samples of the viridis colour map at ten evenly spaced positions, interpolated
/// linearly between: perceptually ordered and readable in grey scale.
const VIRIDIS: [(u8, u8, u8); 10] = [
    (0x44, 0x01, 0x54),
    (0x48, 0x28, 0x78),
    (0x3E, 0x4A, 0x89),
    (0x31, 0x68, 0x8E),
    (0x26, 0x82, 0x8E),
    (0x1F, 0x9E, 0x89),
    (0x35, 0xB7, 0x79),
    (0x6D, 0xCD, 0x59),
    (0xB4, 0xDE, 0x2C),
    (0xFD, 0xE7, 0x25),
];

fn viridis(t: f64) -> (u8, u8, u8) {
    let pos = t.clamp(0.0, 1.0) * (VIRIDIS.len() - 1) as f64;
    let i = (pos.floor() as usize).min(VIRIDIS.len() - 2);
    let f = pos - i as f64;
    let (a, b) = (VIRIDIS[i], VIRIDIS[i + 1]);
    let mix = |x: u8, y: u8| (f64::from(x) + (f64::from(y) - f64::from(x)) * f).round() as u8;
    (mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

// ---------------------------------------------------------------------------------------
// Axes: ranges and ticks.

/// An axis in drawing space (log10 of the values on a log axis).
#[derive(Clone, Debug)]
struct Axis {
    lo: f64,
    hi: f64,
    log: bool,
    /// Labelled ticks with grid lines.
    major: Vec<(f64, String)>,
    /// Unlabelled light grid lines.
    minor: Vec<f64>,
    desc: String,
}

#[derive(Clone, Copy)]
enum Orient {
    /// Along a horizontal axis of this many px: labels must not overlap side by side.
    Horizontal(u32),
    /// Along a vertical axis of this many px.
    Vertical(u32),
}

struct Ticks {
    major: Vec<(f64, String)>,
    minor: Vec<f64>,
}

/// A value in drawing space, if it can be drawn.
fn transform(v: f64, log: bool) -> Option<f64> {
    match (v.is_finite(), log) {
        (true, false) => Some(v),
        (true, true) if v > 0.0 => Some(v.log10()),
        _ => None,
    }
}

fn extent(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    values.fold(None, |acc, v| match acc {
        None => Some((v, v)),
        Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
    })
}

/// `[lo, hi]` widened by `frac` of its span on each side; an empty span is opened around
/// its value (half a decade on a log axis).
fn pad_range(lo: f64, hi: f64, log: bool, frac: f64) -> Result<(f64, f64), PlotError> {
    let span = hi - lo;
    if !span.is_finite() {
        return Err(PlotError::Range);
    }
    let (lo, hi) = if span > 0.0 {
        (lo - span * frac, hi + span * frac)
    } else if log {
        (lo - 0.5, hi + 0.5)
    } else {
        let d = if lo == 0.0 { 1.0 } else { lo.abs() * 0.1 };
        (lo - d, hi + d)
    };
    if (hi - lo).is_finite() && hi > lo {
        Ok((lo, hi))
    } else {
        Err(PlotError::Range)
    }
}

/// An axis over `values` (raw data): exact extent on x (`pad` false), 5 % padding on y;
/// a default range when nothing is drawable.
fn data_axis(
    values: impl Iterator<Item = f64>,
    log: bool,
    desc: &str,
    orient: Orient,
    pad: bool,
) -> Result<Axis, PlotError> {
    let (lo, hi) = match extent(values.filter_map(|v| transform(v, log))) {
        Some((lo, hi)) => {
            let (lo, hi) = pad_range(lo, hi, log, if pad { 0.05 } else { 0.0 })?;
            if pad && log {
                // Out to a nearby decade, so that both ends of the axis are labelled.
                let snap = |v: f64, to: f64| if (v - to).abs() < 0.3 { to } else { v };
                (snap(lo, lo.floor()), snap(hi, hi.ceil()))
            } else {
                (lo, hi)
            }
        }
        // Nothing drawable: an empty unit range (1..10 on a log axis).
        None => (0.0, 1.0),
    };
    let ticks = axis_ticks(lo, hi, log, orient);
    Ok(Axis {
        lo,
        hi,
        log,
        major: ticks.major,
        minor: ticks.minor,
        desc: desc.to_owned(),
    })
}

/// The y axis covering every series and reference line of `plots`.
fn y_axis_for(plots: &[LinePlot], plot_h: u32) -> Result<Axis, PlotError> {
    let log = plots.first().is_some_and(|p| p.log_y);
    let values = plots.iter().flat_map(|p| {
        // Only points whose x is drawable count towards the y range.
        p.series
            .iter()
            .flat_map(|s| s.points.iter())
            .filter(|q| transform(q.0, p.log_x).is_some())
            .map(|q| q.1)
            .chain(p.reference_lines.iter().map(|r| r.1))
    });
    let desc = plots.first().map(|p| p.y_label.as_str()).unwrap_or("");
    data_axis(values, log, desc, Orient::Vertical(plot_h), true)
}

/// The percentile axis: drawing space x = -log10(1 - q), from 0 to the decade at or after
/// `x_max`, labelled at 50 % and at each decade (90 %, 99 %, ...).
fn percentile_axis(x_max: f64, plot_w: u32) -> Axis {
    // f64 quantiles below 1 reach at most 1 - 2^-53, about 16 decades.
    let decades = x_max.ceil().clamp(1.0, 17.0) as u32;
    let hi = f64::from(decades);
    let label = |d: u32| match d {
        1 => "90%".to_owned(),
        2 => "99%".to_owned(),
        _ => format!("99.{}%", "9".repeat(d as usize - 2)),
    };
    // Thin the decade labels when they would run into each other.
    let per_decade = f64::from(plot_w) / hi;
    let widest = text_width(&label(decades), LABEL_PX) + 10;
    let step = (f64::from(widest) / per_decade).ceil().max(1.0) as u32;
    let mut major = Vec::new();
    let half = 2.0_f64.log10();
    if per_decade * half >= f64::from(text_width("50%", LABEL_PX) + 4) {
        major.push((half, "50%".to_owned()));
    }
    let mut minor = Vec::new();
    for d in 1..=decades {
        if d % step == 0 {
            major.push((f64::from(d), label(d)));
        } else {
            minor.push(f64::from(d));
        }
    }
    // Light lines at 1 - q = 5 and 2 (× 10^-d), i.e. 80 %, 95 %, 98 %, ...
    for d in 0..decades {
        for m in [5.0_f64, 2.0] {
            let x = f64::from(d) + (10.0 / m).log10();
            if major.iter().all(|(t, _)| (t - x).abs() > 1e-9) {
                minor.push(x);
            }
        }
    }
    minor.sort_by(f64::total_cmp);
    Axis {
        lo: 0.0,
        hi,
        log: false,
        major,
        minor,
        desc: "percentile".into(),
    }
}

/// Ticks for `[lo, hi]` in drawing space, as many as fit along the axis.
fn axis_ticks(lo: f64, hi: f64, log: bool, orient: Orient) -> Ticks {
    let (len, per_tick) = match orient {
        Orient::Horizontal(w) => (w, 80),
        Orient::Vertical(h) => (h, 36),
    };
    let mut target = (len / per_tick).clamp(2, 10) as usize;
    loop {
        let ticks = if log {
            log_ticks(lo, hi, target)
        } else {
            Ticks {
                major: linear_ticks(lo, hi, target),
                minor: Vec::new(),
            }
        };
        let fits = match orient {
            Orient::Vertical(_) => true,
            Orient::Horizontal(w) => {
                let widest = ticks
                    .major
                    .iter()
                    .map(|(_, l)| text_width(l, LABEL_PX) + 12)
                    .max()
                    .unwrap_or(0);
                // Spacing between neighbours in px against the widest label.
                let n = ticks.major.len().max(1) as f64;
                f64::from(widest) * n <= f64::from(w) * 0.9
            }
        };
        if fits || target <= 2 {
            return ticks;
        }
        target -= 1;
    }
}

/// A "nice" step (1, 2 or 5 × 10^k) giving about `target` intervals over `span`.
fn nice_step(span: f64, target: usize) -> f64 {
    let raw = span / target.max(1) as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let m = raw / mag;
    let nice = if m <= 1.0 {
        1.0
    } else if m <= 2.0 {
        2.0
    } else if m <= 5.0 {
        5.0
    } else {
        10.0
    };
    nice * mag
}

fn linear_ticks(lo: f64, hi: f64, target: usize) -> Vec<(f64, String)> {
    let step = nice_step(hi - lo, target);
    if !(step.is_finite() && step > 0.0) {
        return Vec::new();
    }
    // The tolerance keeps ticks on the ends that division rounds just outside.
    let first = (lo / step - 1e-9).ceil() as i64;
    let last = (hi / step + 1e-9).floor() as i64;
    let max_abs = lo.abs().max(hi.abs());
    (first..=last)
        .take(50)
        .map(|k| {
            let v = k as f64 * step;
            (v, format_tick(v, step, max_abs))
        })
        .collect()
}

/// Ticks for a log axis given in log10 space: 1-2-5 per decade when few decades show,
/// decades (thinned to about `target`) when many do, linear ticks in value space under one
/// decade. Light lines at the other integer multiples while they are not too dense.
fn log_ticks(lo: f64, hi: f64, target: usize) -> Ticks {
    let span = hi - lo;
    let mut minor = Vec::new();
    if span < 1.0 {
        let major = linear_ticks(10f64.powf(lo), 10f64.powf(hi), target.min(5))
            .into_iter()
            .filter(|(v, _)| *v > 0.0)
            .map(|(v, l)| (v.log10(), l))
            .collect();
        return Ticks { major, minor };
    }
    let (d0, d1) = (lo.floor() as i32, hi.ceil() as i32);
    let decades = (d1 - d0).max(1);
    let target = i32::try_from(target.max(1)).unwrap_or(10);
    let mantissas: &[i32] = if 3.0 * span <= f64::from(target + 1) {
        &[1, 2, 5]
    } else {
        &[1]
    };
    let step = if mantissas.len() == 1 {
        (decades + target - 1) / target
    } else {
        1
    };
    let within = |x: f64| x >= lo - 1e-9 && x <= hi + 1e-9;
    let mut labelled = Vec::new();
    for d in d0..=d1 {
        for m in 1..10 {
            let x = f64::from(d) + f64::from(m).log10();
            if !within(x) {
                continue;
            }
            if mantissas.contains(&m) && (m != 1 || d.rem_euclid(step) == 0) {
                labelled.push((x, m, d));
            } else if decades <= 8 || m == 1 {
                minor.push(x);
            }
        }
    }
    // One notation per axis: plain numbers when all are moderate, powers of ten otherwise.
    let plain = labelled.iter().all(|&(_, _, d)| (-3..5).contains(&d));
    let major = labelled
        .into_iter()
        .map(|(x, m, d)| {
            let label = if plain {
                format_value(f64::from(m) * 10f64.powi(d))
            } else {
                pow10_label(m, d)
            };
            (x, label)
        })
        .collect();
    Ticks { major, minor }
}

/// `m × 10^d` written with superscript digits: `10⁻⁶`, `5×10⁴`.
fn pow10_label(m: i32, d: i32) -> String {
    const SUPERSCRIPT: [char; 10] = ['⁰', '¹', '²', '³', '⁴', '⁵', '⁶', '⁷', '⁸', '⁹'];
    let exponent: String = d
        .to_string()
        .chars()
        .map(|c| match c.to_digit(10) {
            Some(i) => SUPERSCRIPT[i as usize],
            None => '⁻',
        })
        .collect();
    if m == 1 {
        format!("10{exponent}")
    } else {
        format!("{m}×10{exponent}")
    }
}

/// A tick value on a linear axis with as many decimals as the step needs.
fn format_tick(v: f64, step: f64, max_abs: f64) -> String {
    // Snap tiny remainders of k * step to zero so "-0" or "1e-17" never appear.
    let v = if v.abs() < step * 1e-6 { 0.0 } else { v };
    if !v.is_finite() {
        return String::new();
    }
    let scientific = !(1e-4..1e6).contains(&max_abs);
    if v == 0.0 && scientific {
        return "0".into();
    }
    if scientific {
        let digits = (max_abs.log10().floor() - step.log10().floor()).clamp(0.0, 6.0) as usize;
        return trim_exponent(&format!("{v:.digits$e}"));
    }
    let decimals = (-step.log10().floor()).clamp(0.0, 10.0) as usize;
    format!("{v:.decimals$}")
}

/// A value with up to 3 significant digits, plain between 1e-4 and 1e6, else `1e6`-style.
fn format_value(v: f64) -> String {
    if !v.is_finite() {
        return String::new();
    }
    if v == 0.0 {
        return "0".into();
    }
    let e = v.abs().log10().floor();
    if !(-4.0..6.0).contains(&e) {
        return trim_exponent(&format!("{v:.2e}"));
    }
    let decimals = (2.0 - e).clamp(0.0, 10.0) as usize;
    let s = format!("{v:.decimals$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_owned()
    } else {
        s
    }
}

/// `2.50e6` → `2.5e6`, `1.00e-5` → `1e-5`.
fn trim_exponent(s: &str) -> String {
    match s.split_once('e') {
        Some((m, e)) if m.contains('.') => {
            format!("{}e{e}", m.trim_end_matches('0').trim_end_matches('.'))
        }
        _ => s.to_owned(),
    }
}

// ---------------------------------------------------------------------------------------
// Panels: one set of axes with lines.

/// A line of a panel in drawing space, split into runs at undrawable points.
struct Line {
    runs: Vec<Vec<(f64, f64)>>,
    colour: RGBColor,
    dashed: bool,
}

struct Panel {
    caption: String,
    x: Axis,
    y: Axis,
    lines: Vec<Line>,
    /// Reference lines `(label, y in drawing space)`.
    refs: Vec<(String, f64)>,
}

struct PanelLayout {
    y_area: u32,
    /// Right margin: room for half of the last x tick label.
    right: u32,
    x_area: u32,
    show_x: bool,
}

impl Panel {
    fn from_plot(plot: &LinePlot, x: Axis, y: Axis, caption: String) -> Self {
        let lines = plot
            .series
            .iter()
            .map(|s| {
                let mut runs = Vec::new();
                let mut run = Vec::new();
                for &(px, py) in &s.points {
                    match (transform(px, x.log), transform(py, y.log)) {
                        (Some(a), Some(b)) => run.push((a, b)),
                        _ if !run.is_empty() => runs.push(std::mem::take(&mut run)),
                        _ => {}
                    }
                }
                if !run.is_empty() {
                    runs.push(run);
                }
                Line {
                    runs,
                    colour: palette(s.colour),
                    dashed: s.style == LineStyle::Dashed,
                }
            })
            .collect();
        let refs = plot
            .reference_lines
            .iter()
            .filter_map(|(l, v)| transform(*v, y.log).map(|t| (sanitize(l), t)))
            .collect();
        Self {
            caption: sanitize(&caption),
            x,
            y,
            lines,
            refs,
        }
    }

    /// Width of the y label area: widest tick label, tick marks, the description.
    fn y_area_width(&self) -> u32 {
        let widest = self
            .y
            .major
            .iter()
            .map(|(_, l)| text_width(l, LABEL_PX))
            .max()
            .unwrap_or(0);
        widest + 14 + desc_room(&self.y.desc) + 4
    }
}

/// Right margin of a panel: at least 18 px, more when the last x tick label (centred on
/// its tick) would stick out of the image.
fn right_margin(x: &Axis) -> u32 {
    x.major
        .last()
        .map_or(18, |(_, l)| (text_width(l, LABEL_PX) / 2 + 6).max(18))
}

/// The label of the tick nearest to `v` (plotters asks for the labels of the key points we
/// gave it, so the nearest is the one).
fn tick_label(ticks: &[(f64, String)], v: f64) -> String {
    ticks
        .iter()
        .min_by(|a, b| (a.0 - v).abs().total_cmp(&(b.0 - v).abs()))
        .map(|t| t.1.clone())
        .unwrap_or_default()
}

type Area<'a> = DrawingArea<SVGBackend<'a>, Shift>;

fn render(
    width: u32,
    height: u32,
    draw: impl for<'a, 'b> FnOnce(&'b Area<'a>) -> Result<(), PlotError>,
) -> Result<String, PlotError> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(drawing)?;
        draw(&root)?;
        root.present().map_err(drawing)?;
    }
    Ok(svg)
}

fn draw_title(area: &Area<'_>, title: &str, width: u32) -> Result<(), PlotError> {
    if title.trim().is_empty() {
        return Ok(());
    }
    let text = fit_text(title, TITLE_PX, width.saturating_sub(20));
    let style = text_style(TITLE_PX, BLACK).pos(Pos::new(HPos::Center, VPos::Top));
    area.draw_text(&text, &style, (to_i32(width) / 2, 8))
        .map_err(drawing)
}

/// An axis as plotters sees it: linear in drawing space, with our ticks as its key points
/// (labelled ones as bold points, grid-only ones as light points).
struct TickAxis {
    lo: f64,
    hi: f64,
    major: Vec<f64>,
    minor: Vec<f64>,
}

impl TickAxis {
    fn new(axis: &Axis) -> Self {
        Self {
            lo: axis.lo,
            hi: axis.hi,
            major: axis.major.iter().map(|t| t.0).collect(),
            minor: axis.minor.clone(),
        }
    }
}

impl Ranged for TickAxis {
    type FormatOption = DefaultFormatting;
    type ValueType = f64;

    fn map(&self, v: &f64, limit: (i32, i32)) -> i32 {
        // Ranges are padded to a positive span before they get here.
        let t = (v - self.lo) / (self.hi - self.lo);
        limit.0 + (f64::from(limit.1 - limit.0) * t).round() as i32
    }

    fn key_points<H: KeyPointHint>(&self, hint: H) -> Vec<f64> {
        if hint.weight().allow_light_points() {
            self.minor.clone()
        } else {
            self.major.clone()
        }
    }

    fn range(&self) -> std::ops::Range<f64> {
        self.lo..self.hi
    }
}

fn draw_panel(area: &Area<'_>, panel: &Panel, layout: &PanelLayout) -> Result<(), PlotError> {
    let (w, h) = area.dim_in_pixel();
    let mut builder = ChartBuilder::on(area);
    builder
        .margin_left(6)
        .margin_right(layout.right)
        .margin_top(8)
        .margin_bottom(if layout.show_x { 4 } else { 6 })
        .x_label_area_size(layout.x_area)
        .y_label_area_size(layout.y_area);
    let caption = fit_text(&panel.caption, CAPTION_PX, w.saturating_sub(40));
    if !caption.trim().is_empty() {
        builder.caption(&caption, text_style(CAPTION_PX, BLACK));
    }
    let mut chart = builder
        .build_cartesian_2d(TickAxis::new(&panel.x), TickAxis::new(&panel.y))
        .map_err(drawing)?;
    let x_fmt = |v: &f64| tick_label(&panel.x.major, *v);
    let y_fmt = |v: &f64| tick_label(&panel.y.major, *v);
    let plot_w = w.saturating_sub(layout.y_area + layout.right + 6);
    let plot_h = h.saturating_sub(layout.x_area + 20);
    let x_desc = fit_text(&panel.x.desc, DESC_PX, plot_w);
    let y_desc = fit_text(&panel.y.desc, DESC_PX, plot_h);
    let mut mesh = chart.configure_mesh();
    mesh.x_label_formatter(&x_fmt)
        .y_label_formatter(&y_fmt)
        .label_style(text_style(LABEL_PX, BLACK))
        .axis_desc_style(text_style(DESC_PX, BLACK))
        .bold_line_style(BLACK.mix(0.15))
        .light_line_style(BLACK.mix(0.05))
        .axis_style(BLACK.mix(0.8));
    if layout.show_x && !x_desc.trim().is_empty() {
        mesh.x_desc(x_desc.as_str());
    }
    if !y_desc.trim().is_empty() {
        mesh.y_desc(y_desc.as_str());
    }
    mesh.draw().map_err(drawing)?;

    for (label, y) in &panel.refs {
        let style = RGBColor(0x55, 0x55, 0x55).stroke_width(1);
        chart
            .draw_series(DashedLineSeries::new(
                [(panel.x.lo, *y), (panel.x.hi, *y)],
                3,
                3,
                style,
            ))
            .map_err(drawing)?;
        if !label.trim().is_empty() {
            // At the left end, where step responses and distributions tend to be low.
            let style = text_style(LABEL_PX, RGBColor(0x44, 0x44, 0x44))
                .pos(Pos::new(HPos::Left, VPos::Bottom));
            let text = fit_text(label, LABEL_PX, plot_w / 2);
            chart
                .draw_series(std::iter::once(
                    EmptyElement::at((panel.x.lo, *y)) + Text::new(text, (4, -3), style),
                ))
                .map_err(drawing)?;
        }
    }
    for line in &panel.lines {
        let style = line.colour.stroke_width(2);
        for run in &line.runs {
            // A run with nothing to join (one point, or all on one spot) is shown as a dot.
            if run.iter().all(|p| p == &run[0]) {
                chart
                    .draw_series(std::iter::once(Circle::new(
                        run[0],
                        3,
                        line.colour.filled(),
                    )))
                    .map_err(drawing)?;
            } else if line.dashed {
                chart
                    .draw_series(DashedLineSeries::new(run.iter().copied(), 7, 4, style))
                    .map_err(drawing)?;
            } else {
                chart
                    .draw_series(LineSeries::new(run.iter().copied(), style))
                    .map_err(drawing)?;
            }
        }
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------
// Legends.

#[derive(Clone, PartialEq)]
struct LegendEntry {
    label: String,
    colour: RGBColor,
    dashed: bool,
}

/// The distinct `(label, colour, style)` of all series, in first-seen order.
fn legend_entries(plots: &[LinePlot]) -> Vec<LegendEntry> {
    let mut out: Vec<LegendEntry> = Vec::new();
    for s in plots.iter().flat_map(|p| p.series.iter()) {
        let entry = LegendEntry {
            label: sanitize(&s.label),
            colour: palette(s.colour),
            dashed: s.style == LineStyle::Dashed,
        };
        if !entry.label.trim().is_empty() && !out.contains(&entry) {
            out.push(entry);
        }
    }
    out
}

/// Legend entries placed in rows: `(row, x offset, label as drawn)`.
fn legend_layout(entries: &[LegendEntry], width: u32) -> Vec<(u32, u32, String)> {
    let usable = width.saturating_sub(40);
    let max_label = usable.saturating_sub(LEGEND_SAMPLE + 8);
    let mut placed = Vec::with_capacity(entries.len());
    let (mut row, mut x) = (0, 0);
    for e in entries {
        let label = fit_text(&e.label, LABEL_PX, max_label);
        let w = LEGEND_SAMPLE + 6 + text_width(&label, LABEL_PX);
        if x > 0 && x + w > usable {
            row += 1;
            x = 0;
        }
        placed.push((row, x, label));
        x += w + 20;
    }
    placed
}

fn legend_height(entries: &[LegendEntry], width: u32) -> u32 {
    match legend_layout(entries, width).last() {
        Some((rows, _, _)) => (rows + 1) * LEGEND_ROW + 10,
        None => 0,
    }
}

fn draw_legend(area: &Area<'_>, entries: &[LegendEntry]) -> Result<(), PlotError> {
    let placed = legend_layout(entries, area.dim_in_pixel().0);
    let style = text_style(LABEL_PX, BLACK).pos(Pos::new(HPos::Left, VPos::Center));
    for (e, (row, x, label)) in entries.iter().zip(&placed) {
        let x = to_i32(20 + x);
        let y = to_i32(4 + row * LEGEND_ROW + LEGEND_ROW / 2);
        let sample = [(x, y), (x + to_i32(LEGEND_SAMPLE), y)];
        let line = e.colour.stroke_width(2);
        if e.dashed {
            area.draw(&DashedPathElement::new(sample, 7, 4, line))
                .map_err(drawing)?;
        } else {
            area.draw(&PathElement::new(sample, line))
                .map_err(drawing)?;
        }
        area.draw_text(label, &style, (x + to_i32(LEGEND_SAMPLE) + 6, y))
            .map_err(drawing)?;
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------
// Heat map cells.

fn fill_rect(
    area: &Area<'_>,
    a: (i32, i32),
    b: (i32, i32),
    colour: RGBColor,
) -> Result<(), PlotError> {
    area.draw(&Rectangle::new([a, b], colour.filled()))
        .map_err(drawing)
}

/// Fill of a cell without data.
const NO_DATA: RGBColor = RGBColor(0xE4, 0xE4, 0xE4);

/// A light grey rectangle crossed by diagonal lines: a cell without data.
fn hatched_rect(area: &Area<'_>, a: (i32, i32), b: (i32, i32)) -> Result<(), PlotError> {
    fill_rect(area, a, b, NO_DATA)?;
    let (x0, y0, x1, y1) = (a.0, a.1, b.0, b.1);
    let (w, h) = (x1 - x0, y1 - y0);
    if w <= 0 || h <= 0 {
        return Ok(());
    }
    let style = RGBColor(0xA8, 0xA8, 0xA8).stroke_width(1);
    // Lines x - y = c (rising to the right on screen: y grows downwards), clipped to the cell.
    let mut c = -h + 6;
    while c < w {
        let start = (x0 + c.max(0), y1 - (-c).max(0));
        let len = (w - c.max(0)).min(h - (-c).max(0));
        let end = (start.0 + len, start.1 - len);
        area.draw(&PathElement::new([start, end], style))
            .map_err(drawing)?;
        c += 7;
    }
    Ok(())
}

/// Centred text in a cell, white on dark colours, black on light ones, shrunk to fit.
fn draw_cell_text(
    area: &Area<'_>,
    text: &str,
    a: (i32, i32),
    b: (i32, i32),
    colour: Option<(u8, u8, u8)>,
) -> Result<(), PlotError> {
    if text.trim().is_empty() {
        return Ok(());
    }
    let (w, h) = (to_u32(b.0 - a.0), to_u32(b.1 - a.1));
    let n = sanitize(text).chars().count().max(1) as f64;
    let px = (f64::from(w.saturating_sub(4)) / (n * 0.6))
        .min(f64::from(h) * 0.5)
        .min(12.0)
        .floor();
    if px < 7.0 {
        return Ok(());
    }
    let light = colour.is_some_and(|(r, g, b)| {
        0.299 * f64::from(r) + 0.587 * f64::from(g) + 0.114 * f64::from(b) > 140.0
    }) || colour.is_none();
    let ink = if light { BLACK } else { WHITE };
    let style = text_style(px, ink).pos(Pos::new(HPos::Center, VPos::Center));
    let text = fit_text(text, px, w.saturating_sub(2));
    area.draw_text(&text, &style, ((a.0 + b.0) / 2, (a.1 + b.1) / 2))
        .map_err(drawing)
}

#[cfg(test)]
mod tests;
