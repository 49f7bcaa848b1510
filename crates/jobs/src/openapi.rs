//! OpenAPI schemas for the parts of the spec that serde handles by hand (feature `openapi`).

use utoipa::openapi::schema::{
    AdditionalProperties, ArrayBuilder, ObjectBuilder, OneOfBuilder, Schema, Type,
};

fn text_target(key: &str, description: &str) -> Schema {
    ObjectBuilder::new()
        .title(Some(key))
        .property(
            key,
            ObjectBuilder::new()
                .schema_type(Type::String)
                .min_length(Some(1))
                .description(Some(description)),
        )
        .required(key)
        .additional_properties(Some(AdditionalProperties::FreeForm(false)))
        .into()
}

/// `TargetSpec`: one of `{preset, ...options}`, `{points_m}`, `{svg}`, `{csv}`.
pub fn target_schema() -> Schema {
    let preset = ObjectBuilder::new()
        .title(Some("preset"))
        .property(
            "preset",
            ObjectBuilder::new()
                .schema_type(Type::String)
                .description(Some(
                    "Preset name (GET /api/presets); other keys are its options",
                )),
        )
        .required("preset")
        .additional_properties(Some(AdditionalProperties::FreeForm(true)));
    let point = ArrayBuilder::new()
        .items(ObjectBuilder::new().schema_type(Type::Number))
        .min_items(Some(2))
        .max_items(Some(2));
    let points = ObjectBuilder::new()
        .title(Some("points_m"))
        .property(
            "points_m",
            ArrayBuilder::new()
                .items(point)
                .min_items(Some(2))
                .description(Some("Polyline vertices [x, y] in metres")),
        )
        .required("points_m")
        .additional_properties(Some(AdditionalProperties::FreeForm(false)));
    OneOfBuilder::new()
        .item(preset)
        .item(points)
        .item(text_target(
            "svg",
            "An SVG document, read in its physical units",
        ))
        .item(text_target(
            "csv",
            "CSV text with header x_m,y_m or x_mm,y_mm",
        ))
        .description(Some("The target curve; the key present picks the kind"))
        .into()
}
