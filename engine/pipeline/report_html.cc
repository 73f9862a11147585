#include "pipeline/report_html.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

namespace deltavol::pipeline {
namespace {

constexpr const char* kStyle = R"css(
body { font: 14px/1.45 system-ui, sans-serif; color: #222; margin: 2em auto; max-width: 60em; }
h1 { font-size: 1.5em; margin-bottom: 0.2em; } h2 { font-size: 1.15em; margin-top: 1.6em; }
table { border-collapse: collapse; margin: 0.5em 0; }
td, th { border: 1px solid #ccc; padding: 0.2em 0.6em; text-align: left; vertical-align: top; }
th { background: #f2f2f2; } td.n { text-align: right; font-variant-numeric: tabular-nums; }
.big { font-size: 1.3em; font-weight: 600; } .warn { color: #9a4b00; }
figure { display: inline-block; margin: 0.5em 1em 0.5em 0; } figcaption { font-size: 0.9em; }
img { max-width: 28em; border: 1px solid #ddd; }
@media print { body { margin: 0; max-width: none; } h2 { break-after: avoid; }
  figure, table { break-inside: avoid; } }
)css";

std::string Num(double v, int digits = 4) {
  char b[64];
  std::snprintf(b, sizeof b, "%.*g", digits, v);
  return b;
}

std::string Fixed(double v, int decimals) {
  char b[64];
  std::snprintf(b, sizeof b, "%.*f", decimals, v);
  return b;
}

std::string Base64(const std::string& in) {
  static constexpr char kAlphabet[] =
      "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  out.reserve((in.size() + 2) / 3 * 4);
  for (size_t i = 0; i < in.size(); i += 3) {
    uint32_t v = static_cast<uint8_t>(in[i]) << 16;
    if (i + 1 < in.size()) v |= static_cast<uint8_t>(in[i + 1]) << 8;
    if (i + 2 < in.size()) v |= static_cast<uint8_t>(in[i + 2]);
    out += kAlphabet[v >> 18 & 63];
    out += kAlphabet[v >> 12 & 63];
    out += i + 1 < in.size() ? kAlphabet[v >> 6 & 63] : '=';
    out += i + 2 < in.size() ? kAlphabet[v & 63] : '=';
  }
  return out;
}

std::string Row(const std::string& key, const std::string& value) {
  return "<tr><th>" + HtmlEscape(key) + "</th><td>" + value + "</td></tr>\n";
}

// Signed distances of the points that are not outliers, in 40 bins over [-R, R] (beyond:
// the end bins), bar heights log10(1 + count), coloured by the deviation map.
std::string Histogram(const DeviationCloud& d) {
  constexpr int kBins = 40;
  std::vector<uint64_t> bins(kBins, 0);
  const double R = d.range_mm;
  for (size_t i = 0; i < d.signed_distance.size(); ++i) {
    if (d.point_class[i] == static_cast<uint8_t>(PointClass::kOutlier)) continue;
    const double t = (d.signed_distance[i] / R + 1) / 2 * kBins;
    ++bins[static_cast<size_t>(std::clamp(static_cast<int>(std::floor(t)), 0, kBins - 1))];
  }
  double top = 1;
  for (uint64_t b : bins) top = std::max(top, std::log10(1.0 + static_cast<double>(b)));
  constexpr int W = 600, H = 200, bar = W / kBins;
  std::string svg = "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"" + std::to_string(W + 60) +
                    "\" height=\"" + std::to_string(H + 50) +
                    "\" role=\"img\" aria-label=\"deviation histogram\">\n";
  for (int k = 0; k < kBins; ++k) {
    const double h = std::log10(1.0 + static_cast<double>(bins[k])) / top * H;
    const auto c = DeviationColour((k + 0.5) / kBins * 2 * R - R, R);
    char rect[256];
    std::snprintf(rect, sizeof rect,
                  "<rect x=\"%d\" y=\"%.1f\" width=\"%d\" height=\"%.1f\" fill=\"rgb(%d,%d,%d)\">"
                  "<title>%llu points</title></rect>\n",
                  40 + k * bar, H - h + 10, bar - 1, h, c[0], c[1], c[2],
                  static_cast<unsigned long long>(bins[k]));
    svg += rect;
  }
  svg += "<line x1=\"40\" y1=\"" + std::to_string(H + 10) + "\" x2=\"" + std::to_string(40 + W) +
         "\" y2=\"" + std::to_string(H + 10) + "\" stroke=\"#444\"/>\n";
  for (int k = 0; k <= 4; ++k) {
    const int x = 40 + k * W / 4;
    svg += "<text x=\"" + std::to_string(x) + "\" y=\"" + std::to_string(H + 28) +
           "\" font-size=\"12\" text-anchor=\"middle\">" + Num(-R + k * R / 2, 3) + "</text>\n";
  }
  svg += "<text x=\"" + std::to_string(40 + W / 2) + "\" y=\"" + std::to_string(H + 46) +
         "\" font-size=\"12\" text-anchor=\"middle\">signed distance to the CAD surface (mm); "
         "bar height log10(1 + points)</text>\n</svg>\n";
  return svg;
}

}  // namespace

std::string HtmlEscape(const std::string& text) {
  std::string out;
  out.reserve(text.size());
  for (char c : text) {
    switch (c) {
      case '&':
        out += "&amp;";
        break;
      case '<':
        out += "&lt;";
        break;
      case '>':
        out += "&gt;";
        break;
      case '"':
        out += "&quot;";
        break;
      case '\'':
        out += "&#39;";
        break;
      default:
        out += c;
    }
  }
  return out;
}

namespace {

// The summary table: totals, mass, inputs, when and in which frame.
std::string SummaryHtml(const ReportContext& c, const PipelineSettings& s, const PipelineResult& r,
                        const std::string& generated) {
  const double density = s.report.density_g_cm3;
  std::string h;
  h += "<h2>Summary</h2>\n<table>\n";
  h += Row("Delta volume (material to add)",
           "<span class=\"big\" id=\"total-volume\">" + Fixed(r.total_volume_mm3, 3) +
               " mm&sup3;</span> &plusmn; " + Fixed(r.total_uncertainty.total_mm3, 3) +
               " mm&sup3; in " + std::to_string(r.regions.size()) + " region(s)");
  if (density > 0) {
    h += Row("Mass at " + Num(density) + " g/cm³",
             Fixed(r.total_volume_mm3 * density * 1e-3, 3) + " g");
  }
  h += Row("Excess (to machine off)", Fixed(r.total_excess_volume_mm3, 3) + " mm&sup3; in " +
                                          std::to_string(r.excess_regions.size()) + " region(s)");
  h += Row("Part (reference mesh)",
           HtmlEscape(c.mesh.path) + ", " + std::to_string(c.mesh.used_count) + " triangles");
  h +=
      Row("Scan", HtmlEscape(c.scan.path) + ", " + std::to_string(c.scan.used_count) + " points, " +
                      std::to_string(r.outliers_removed + r.statistical_outliers_removed) +
                      " removed as outliers");
  h += Row("Generated", HtmlEscape(generated) + " by deltavol " + kPipelineVersion);
  h += Row("Frame", s.output_frame == PipelineSettings::OutputFrame::kScan
                        ? "scan (outputs in the scan's frame)"
                        : "mesh (outputs in the CAD frame)");
  h += "</table>\n<p>The uncertainty is one standard deviation from the scan noise and the pose, "
       "plus a bound for surfaces no station saw (docs/report.md); it does not include "
       "systematic effects.</p>\n";
  return h;
}

// One row per region: volume, uncertainty, depths, area, mass, construction, unseen area.
std::string RegionsHtml(const PipelineSettings& s, const PipelineResult& r) {
  const double density = s.report.density_g_cm3;
  std::string h;
  h += "<h2>Regions</h2>\n";
  if (r.regions.empty())
    h += "<p>No damage found.</p>\n";
  else {
    h += "<table id=\"regions\">\n<tr><th>region</th><th>volume (mm&sup3;)</th><th>&plusmn;</th>"
         "<th>max depth (mm)</th><th>mean depth (mm)</th><th>area (mm&sup2;)</th>" +
         std::string(density > 0 ? "<th>mass (g)</th>" : "") +
         "<th>construction</th><th>unseen (mm&sup2;)</th></tr>\n";
    for (const RegionResult& g : r.regions) {
      h += "<tr><td>region-" + std::to_string(g.id) + "</td><td class=\"n\">" +
           Fixed(g.volume.volume_mm3, 3) + "</td><td class=\"n\">" +
           Fixed(g.uncertainty.total_mm3, 3) + "</td><td class=\"n\">" +
           Fixed(g.volume.max_depth_mm, 3) + "</td><td class=\"n\">" +
           Fixed(g.volume.mean_depth_mm, 3) + "</td><td class=\"n\">" +
           Fixed(g.volume.area_mm2, 2) + "</td>" +
           (density > 0
                ? "<td class=\"n\">" + Fixed(g.volume.volume_mm3 * density * 1e-3, 3) + "</td>"
                : "") +
           "<td>" + HtmlEscape(g.construction) + " (" + HtmlEscape(g.construction_reason) +
           ")</td><td class=\"n\">" + Fixed(g.unseen_area_mm2, 2) + "</td></tr>\n";
    }
    h += "</table>\n";
  }
  return h;
}

// The deviation histogram, the point classes and the thresholds.
std::string DeviationHtml(const PipelineResult& r, const DeviationCloud& d) {
  std::string h;
  h += "<h2>Deviation of the scan from the CAD surface</h2>\n" + Histogram(d);
  static constexpr const char* kClasses[5] = {"fit", "damaged", "excess", "noise", "outlier"};
  h += "<table>\n<tr>";
  for (const char* k : kClasses) h += std::string("<th>") + k + "</th>";
  h += "</tr>\n<tr>";
  for (uint64_t n : d.counts) h += "<td class=\"n\">" + std::to_string(n) + "</td>";
  h += "</tr>\n</table>\n<p>Colour map: blue at &minus;" + Num(d.range_mm, 3) +
       " mm, grey at 0, red at +" + Num(d.range_mm, 3) + " mm. Thresholds: damage below &minus;" +
       Num(r.high_threshold_mm, 3) + " mm (grown to &minus;" + Num(r.low_threshold_mm, 3) +
       " mm), noise &sigma; " + Num(r.noise_sigma_mm, 3) + " mm.</p>\n";
  return h;
}

// The pose's quality, then the warnings.
std::string RegistrationAndWarningsHtml(const ReportContext& c, const PipelineResult& r) {
  std::string h;
  h += "<h2>Registration</h2>\n<table>\n";
  h += Row("Converged", r.registration.converged ? "yes" : "<span class=\"warn\">no</span>");
  h += Row("RMS of inliers", Num(r.registration.rms_mm, 3) + " mm");
  h += Row("Inlier fraction", Num(r.registration.inlier_fraction, 4));
  h += Row("Residual scale (noise estimate)", Num(r.registration_sigma_mm, 3) + " mm");
  h += Row("Pose standard deviation",
           Num(r.translation_stddev_mm, 3) + " mm, " + Num(r.rotation_stddev_deg, 3) + "&deg;");
  h += Row("Free directions (symmetry)", std::to_string(r.free_dofs));
  h += "</table>\n";
  h += "<h2>Warnings</h2>\n";
  std::vector<std::string> warnings = c.input_warnings;
  warnings.insert(warnings.end(), r.warnings.begin(), r.warnings.end());
  if (warnings.empty())
    h += "<p>None.</p>\n";
  else {
    h += "<ul id=\"warnings\">\n";
    for (const std::string& w : warnings) h += "<li class=\"warn\">" + HtmlEscape(w) + "</li>\n";
    h += "</ul>\n";
  }
  return h;
}

}  // namespace

std::string ReportHtml(const ReportContext& c, const PipelineSettings& s, const PipelineResult& r,
                       const DeviationCloud& d, const std::vector<HtmlPicture>& pictures,
                       const std::string& generated) {
  std::string h =
      "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
      "<title>deltavol report: " +
      HtmlEscape(c.mesh.path) + "</title>\n<style>" + kStyle + "</style>\n</head>\n<body>\n";
  h += "<h1>Delta volume report</h1>\n<p>" + HtmlEscape(c.mesh.path) + " with scan " +
       HtmlEscape(c.scan.path) + "</p>\n";
  h += SummaryHtml(c, s, r, generated);
  h += RegionsHtml(s, r);
  if (!pictures.empty()) {
    h += "<h2>Pictures</h2>\n";
    for (const HtmlPicture& p : pictures) {
      h += "<figure><img alt=\"" + HtmlEscape(p.title) + "\" src=\"data:image/png;base64," +
           Base64(p.png) + "\"><figcaption>" + HtmlEscape(p.title) + " (" + HtmlEscape(p.file) +
           ")</figcaption></figure>\n";
    }
  }
  h += DeviationHtml(r, d);
  h += RegistrationAndWarningsHtml(c, r);
  h += "</body>\n</html>\n";
  return h;
}

}  // namespace deltavol::pipeline
