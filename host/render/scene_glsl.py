"""GLSL of the arm scene (host.render.scene): the lit instanced meshes, with and without the
belly marks' hatches, and the grid lines."""

VERTEX = """
#version 330
uniform mat4 u_view_proj;
in vec3 in_pos;
in vec3 in_normal;
in mat4 in_model;
in vec4 in_colour;
out vec3 v_normal;
out vec4 v_colour;
void main() {
    gl_Position = u_view_proj * (in_model * vec4(in_pos, 1.0));  // two mat4 × vec4, no mat4 × mat4
    // the normal matrix transpose(inverse(A)) up to the factor 1/det(A) > 0, which the fragment's
    // normalize() removes: A's cofactors, three cross products instead of a 4×4 inverse per
    // vertex (llvmpipe runs vertex shaders on the CPU)
    mat3 a = mat3(in_model);
    mat3 cof = mat3(cross(a[1], a[2]), cross(a[2], a[0]), cross(a[0], a[1]));
    v_normal = cof * in_normal;
    v_colour = in_colour;
}
"""

def _lit_fragment(hatches: str = "", uniforms: str = "") -> str:
    """The lit meshes' fragment shader: Lambert plus ambient, then `hatches` (GLSL changing
    `rgb`) with their `uniforms`."""
    return f"""
#version 330
uniform vec3 u_light;
uniform float u_ambient;
{uniforms}in vec3 v_normal;
in vec4 v_colour;
out vec4 f_colour;
void main() {{
    float diffuse = max(dot(normalize(v_normal), u_light), 0.0);
    vec3 rgb = v_colour.rgb * (u_ambient + (1.0 - u_ambient) * diffuse);
{hatches}    f_colour = vec4(rgb, 1.0);
}}
"""


FRAGMENT = _lit_fragment()

# the same, with a belly's mark (geometry.MARK_*) in alpha: 0.75 diagonal hatch, 0.5
# cross-hatch; only the marked bellies are drawn with it (llvmpipe computes both branches
# for every fragment)
HATCH_FRAGMENT = _lit_fragment(
    # the hatches in the scene's own pixels, row 0 at its top whether the frame is drawn upside
    # down (offscreen) or not (a window): (x of its left edge, y of its top edge, ±1 a row)
    uniforms="uniform vec3 u_origin;\n",
    hatches="""
    vec2 p = vec2(gl_FragCoord.x - u_origin.x,
                  u_origin.z * (gl_FragCoord.y - u_origin.y));
    float up = mod(p.x + p.y, 8.0);
    float down = mod(p.x - p.y + 1024.0, 8.0);
    if (v_colour.a < 0.875 && v_colour.a >= 0.625 && up < 3.0) rgb *= 0.35;
    if (v_colour.a < 0.625 && (up < 2.0 || down < 2.0)) rgb *= 0.45;
""")
UNMARKED = 0.875  # a colour's alpha at or above this: no mark (geometry.MARK_NONE is 1)

LINE_VERTEX = """
#version 330
uniform mat4 u_view_proj;
in vec3 in_pos;
void main() { gl_Position = u_view_proj * vec4(in_pos, 1.0); }
"""

LINE_FRAGMENT = """
#version 330
uniform vec3 u_colour;
out vec4 f_colour;
void main() { f_colour = vec4(u_colour, 1.0); }
"""
