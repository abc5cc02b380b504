<?xml version="1.0" encoding="utf-8"?>
<annotations>
  <version>1.1</version>
  <meta><task><labels><label><name>guardrail_post</name></label></labels></task></meta>
  <image id="0" name="a.jpg" width="64" height="48">
    <box label="guardrail_post" source="manual" occluded="1" xtl="1" ytl="2" xbr="4" ybr="6" z_order="0">
      <attribute name="ignore">true</attribute>
      <attribute name="note">a &amp; b</attribute>
    </box>
  </image>
</annotations>
