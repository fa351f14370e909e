<?xml version="1.0" encoding="utf-8"?>
<!-- A small Mitsuba 3 scene file: a faceted mesh (loaded by a path relative to
     this file) on a checkered floor under an area light and a dim sky.
     denoisebench replaces the integrator, film, sampler and sensor pose; the
     sensor's fov is used when the camera path gives none. -->
<scene version="3.0.0">
    <integrator type="path"/>
    <sensor type="perspective">
        <float name="fov" value="55"/>
        <string name="fov_axis" value="x"/>
        <transform name="to_world">
            <lookat origin="0, 1.2, 2.6" target="0, 0.4, 0" up="0, 1, 0"/>
        </transform>
    </sensor>

    <bsdf type="roughplastic" id="floor-mat">
        <float name="alpha" value="0.2"/>
        <texture type="checkerboard" name="diffuse_reflectance">
            <rgb name="color0" value="0.1, 0.12, 0.15"/>
            <rgb name="color1" value="0.75, 0.72, 0.65"/>
            <transform name="to_uv">
                <scale x="12" y="12"/>
            </transform>
        </texture>
    </bsdf>

    <shape type="rectangle">
        <transform name="to_world">
            <scale value="3"/>
            <rotate x="1" angle="-90"/>
        </transform>
        <ref id="floor-mat"/>
    </shape>

    <shape type="obj">
        <string name="filename" value="meshes/icosphere.obj"/>
        <transform name="to_world">
            <translate x="-0.45" y="0.4" z="0"/>
        </transform>
        <bsdf type="roughconductor">
            <string name="material" value="Cu"/>
            <float name="alpha" value="0.25"/>
        </bsdf>
    </shape>

    <shape type="obj">
        <string name="filename" value="meshes/icosphere.obj"/>
        <transform name="to_world">
            <scale value="0.7"/>
            <translate x="0.55" y="0.28" z="0.3"/>
        </transform>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.2, 0.45, 0.7"/>
        </bsdf>
    </shape>

    <shape type="rectangle">
        <transform name="to_world">
            <scale value="0.4"/>
            <rotate x="1" angle="90"/>
            <translate x="0.3" y="2.2" z="0.4"/>
        </transform>
        <emitter type="area">
            <rgb name="radiance" value="12, 11, 10"/>
        </emitter>
    </shape>

    <emitter type="constant">
        <rgb name="radiance" value="0.15, 0.18, 0.22"/>
    </emitter>
</scene>
