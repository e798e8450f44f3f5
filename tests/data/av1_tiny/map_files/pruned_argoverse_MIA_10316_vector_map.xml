<?xml version="1.0" encoding="UTF-8"?>
<ArgoverseVectorMap>
  <node id="0" x="3000.0000" y="1200.0000" />
  <node id="1" x="3003.0000" y="1200.0200" />
  <node id="2" x="3006.0000" y="1200.0400" />
  <node id="3" x="3009.0000" y="1200.0600" />
  <node id="4" x="3012.0000" y="1200.0800" />
  <node id="5" x="3015.0000" y="1200.1000" />
  <node id="6" x="3018.0000" y="1200.1200" />
  <node id="7" x="3021.0000" y="1200.1400" />
  <node id="8" x="3024.0000" y="1200.1600" />
  <node id="9" x="3027.0000" y="1200.1800" />
  <node id="10" x="3027.0000" y="1200.0000" />
  <node id="11" x="3030.0000" y="1200.0200" />
  <node id="12" x="3033.0000" y="1200.0400" />
  <node id="13" x="3036.0000" y="1200.0600" />
  <node id="14" x="3039.0000" y="1200.0800" />
  <node id="15" x="3042.0000" y="1200.1000" />
  <node id="16" x="3045.0000" y="1200.1200" />
  <node id="17" x="3048.0000" y="1200.1400" />
  <node id="18" x="3051.0000" y="1200.1600" />
  <node id="19" x="3054.0000" y="1200.1800" />
  <node id="20" x="3054.0000" y="1200.0000" />
  <node id="21" x="3057.0000" y="1200.0200" />
  <node id="22" x="3060.0000" y="1200.0400" />
  <node id="23" x="3063.0000" y="1200.0600" />
  <node id="24" x="3066.0000" y="1200.0800" />
  <node id="25" x="3069.0000" y="1200.1000" />
  <node id="26" x="3072.0000" y="1200.1200" />
  <node id="27" x="3075.0000" y="1200.1400" />
  <node id="28" x="3078.0000" y="1200.1600" />
  <node id="29" x="3081.0000" y="1200.1800" />
  <node id="30" x="3081.0000" y="1200.0000" />
  <node id="31" x="3084.0000" y="1200.0200" />
  <node id="32" x="3087.0000" y="1200.0400" />
  <node id="33" x="3090.0000" y="1200.0600" />
  <node id="34" x="3093.0000" y="1200.0800" />
  <node id="35" x="3096.0000" y="1200.1000" />
  <node id="36" x="3099.0000" y="1200.1200" />
  <node id="37" x="3102.0000" y="1200.1400" />
  <node id="38" x="3105.0000" y="1200.1600" />
  <node id="39" x="3108.0000" y="1200.1800" />
  <node id="40" x="3108.0000" y="1200.0000" />
  <node id="41" x="3111.0000" y="1200.0200" />
  <node id="42" x="3114.0000" y="1200.0400" />
  <node id="43" x="3117.0000" y="1200.0600" />
  <node id="44" x="3120.0000" y="1200.0800" />
  <node id="45" x="3123.0000" y="1200.1000" />
  <node id="46" x="3126.0000" y="1200.1200" />
  <node id="47" x="3129.0000" y="1200.1400" />
  <node id="48" x="3132.0000" y="1200.1600" />
  <node id="49" x="3135.0000" y="1200.1800" />
  <node id="50" x="3135.0000" y="1200.0000" />
  <node id="51" x="3138.0000" y="1200.0200" />
  <node id="52" x="3141.0000" y="1200.0400" />
  <node id="53" x="3144.0000" y="1200.0600" />
  <node id="54" x="3147.0000" y="1200.0800" />
  <node id="55" x="3150.0000" y="1200.1000" />
  <node id="56" x="3153.0000" y="1200.1200" />
  <node id="57" x="3156.0000" y="1200.1400" />
  <node id="58" x="3159.0000" y="1200.1600" />
  <node id="59" x="3162.0000" y="1200.1800" />
  <node id="60" x="3000.0000" y="1203.8000" />
  <node id="61" x="3003.0000" y="1203.8200" />
  <node id="62" x="3006.0000" y="1203.8400" />
  <node id="63" x="3009.0000" y="1203.8600" />
  <node id="64" x="3012.0000" y="1203.8800" />
  <node id="65" x="3015.0000" y="1203.9000" />
  <node id="66" x="3018.0000" y="1203.9200" />
  <node id="67" x="3021.0000" y="1203.9400" />
  <node id="68" x="3024.0000" y="1203.9600" />
  <node id="69" x="3027.0000" y="1203.9800" />
  <node id="70" x="3027.0000" y="1203.8000" />
  <node id="71" x="3030.0000" y="1203.8200" />
  <node id="72" x="3033.0000" y="1203.8400" />
  <node id="73" x="3036.0000" y="1203.8600" />
  <node id="74" x="3039.0000" y="1203.8800" />
  <node id="75" x="3042.0000" y="1203.9000" />
  <node id="76" x="3045.0000" y="1203.9200" />
  <node id="77" x="3048.0000" y="1203.9400" />
  <node id="78" x="3051.0000" y="1203.9600" />
  <node id="79" x="3054.0000" y="1203.9800" />
  <node id="80" x="3054.0000" y="1203.8000" />
  <node id="81" x="3057.0000" y="1203.8200" />
  <node id="82" x="3060.0000" y="1203.8400" />
  <node id="83" x="3063.0000" y="1203.8600" />
  <node id="84" x="3066.0000" y="1203.8800" />
  <node id="85" x="3069.0000" y="1203.9000" />
  <node id="86" x="3072.0000" y="1203.9200" />
  <node id="87" x="3075.0000" y="1203.9400" />
  <node id="88" x="3078.0000" y="1203.9600" />
  <node id="89" x="3081.0000" y="1203.9800" />
  <node id="90" x="3081.0000" y="1203.8000" />
  <node id="91" x="3084.0000" y="1203.8200" />
  <node id="92" x="3087.0000" y="1203.8400" />
  <node id="93" x="3090.0000" y="1203.8600" />
  <node id="94" x="3093.0000" y="1203.8800" />
  <node id="95" x="3096.0000" y="1203.9000" />
  <node id="96" x="3099.0000" y="1203.9200" />
  <node id="97" x="3102.0000" y="1203.9400" />
  <node id="98" x="3105.0000" y="1203.9600" />
  <node id="99" x="3108.0000" y="1203.9800" />
  <node id="100" x="3108.0000" y="1203.8000" />
  <node id="101" x="3111.0000" y="1203.8200" />
  <node id="102" x="3114.0000" y="1203.8400" />
  <node id="103" x="3117.0000" y="1203.8600" />
  <node id="104" x="3120.0000" y="1203.8800" />
  <node id="105" x="3123.0000" y="1203.9000" />
  <node id="106" x="3126.0000" y="1203.9200" />
  <node id="107" x="3129.0000" y="1203.9400" />
  <node id="108" x="3132.0000" y="1203.9600" />
  <node id="109" x="3135.0000" y="1203.9800" />
  <node id="110" x="3135.0000" y="1203.8000" />
  <node id="111" x="3138.0000" y="1203.8200" />
  <node id="112" x="3141.0000" y="1203.8400" />
  <node id="113" x="3144.0000" y="1203.8600" />
  <node id="114" x="3147.0000" y="1203.8800" />
  <node id="115" x="3150.0000" y="1203.9000" />
  <node id="116" x="3153.0000" y="1203.9200" />
  <node id="117" x="3156.0000" y="1203.9400" />
  <node id="118" x="3159.0000" y="1203.9600" />
  <node id="119" x="3162.0000" y="1203.9800" />
  <node id="120" x="3081.0000" y="1200.0000" />
  <node id="121" x="3086.0000" y="1197.0000" />
  <node id="122" x="3088.0000" y="1192.0000" />
  <node id="123" x="3088.5000" y="1186.0000" />
  <way lane_id="9600000">
    <tag k="has_traffic_control" v="False" />
    <tag k="turn_direction" v="NONE" />
    <tag k="is_intersection" v="False" />
    <tag k="l_neighbor_id" v="None" />
    <tag k="r_neighbor_id" v="None" />
    <nd ref="0" />
    <nd ref="1" />
    <nd ref="2" />
    <nd ref="3" />
    <nd ref="4" />
    <nd ref="5" />
    <nd ref="6" />
    <nd ref="7" />
    <nd ref="8" />
    <nd ref="9" />
    <tag k="successor" v="9600001" />
  </way>
  <way lane_id="9600001">
    <tag k="has_traffic_control" v="False" />
    <tag k="turn_direction" v="NONE" />
    <tag k="is_intersection" v="False" />
    <tag k="l_neighbor_id" v="None" />
    <tag k="r_neighbor_id" v="None" />
    <nd ref="10" />
    <nd ref="11" />
    <nd ref="12" />
    <nd ref="13" />
    <nd ref="14" />
    <nd ref="15" />
    <nd ref="16" />
    <nd ref="17" />
    <nd ref="18" />
    <nd ref="19" />
    <tag k="predecessor" v="9600000" />
    <tag k="successor" v="9600002" />
  </way>
  <way lane_id="9600002">
    <tag k="has_traffic_control" v="False" />
    <tag k="turn_direction" v="NONE" />
    <tag k="is_intersection" v="False" />
    <tag k="l_neighbor_id" v="None" />
    <tag k="r_neighbor_id" v="None" />
    <nd ref="20" />
    <nd ref="21" />
    <nd ref="22" />
    <nd ref="23" />
    <nd ref="24" />
    <nd ref="25" />
    <nd ref="26" />
    <nd ref="27" />
    <nd ref="28" />
    <nd ref="29" />
    <tag k="predecessor" v="9600001" />
    <tag k="successor" v="9600003" />
  </way>
  <way lane_id="9600003">
    <tag k="has_traffic_control" v="True" />
    <tag k="turn_direction" v="NONE" />
    <tag k="is_intersection" v="True" />
    <tag k="l_neighbor_id" v="None" />
    <tag k="r_neighbor_id" v="None" />
    <nd ref="30" />
    <nd ref="31" />
    <nd ref="32" />
    <nd ref="33" />
    <nd ref="34" />
    <nd ref="35" />
    <nd ref="36" />
    <nd ref="37" />
    <nd ref="38" />
    <nd ref="39" />
    <tag k="predecessor" v="9600002" />
    <tag k="successor" v="9600004" />
  </way>
  <way lane_id="9600004">
    <tag k="has_traffic_control" v="False" />
    <tag k="turn_direction" v="NONE" />
    <tag k="is_intersection" v="False" />
    <tag k="l_neighbor_id" v="None" />
    <tag k="r_neighbor_id" v="None" />
    <nd ref="40" />
    <nd ref="41" />
    <nd ref="42" />
    <nd ref="43" />
    <nd ref="44" />
    <nd ref="45" />
    <nd ref="46" />
    <nd ref="47" />
    <nd ref="48" />
    <nd ref="49" />
    <tag k="predecessor" v="9600003" />
    <tag k="successor" v="9600005" />
  </way>
  <way lane_id="9600005">
    <tag k="has_traffic_control" v="False" />
    <tag k="turn_direction" v="NONE" />
    <tag k="is_intersection" v="False" />
    <tag k="l_neighbor_id" v="None" />
    <tag k="r_neighbor_id" v="None" />
    <nd ref="50" />
    <nd ref="51" />
    <nd ref="52" />
    <nd ref="53" />
    <nd ref="54" />
    <nd ref="55" />
    <nd ref="56" />
    <nd ref="57" />
    <nd ref="58" />
    <nd ref="59" />
    <tag k="predecessor" v="9600004" />
  </way>
  <way lane_id="9600100">
    <tag k="has_traffic_control" v="False" />
    <tag k="turn_direction" v="NONE" />
    <tag k="is_intersection" v="False" />
    <tag k="l_neighbor_id" v="None" />
    <tag k="r_neighbor_id" v="None" />
    <nd ref="60" />
    <nd ref="61" />
    <nd ref="62" />
    <nd ref="63" />
    <nd ref="64" />
    <nd ref="65" />
    <nd ref="66" />
    <nd ref="67" />
    <nd ref="68" />
    <nd ref="69" />
    <tag k="successor" v="9600101" />
  </way>
  <way lane_id="9600101">
    <tag k="has_traffic_control" v="False" />
    <tag k="turn_direction" v="NONE" />
    <tag k="is_intersection" v="False" />
    <tag k="l_neighbor_id" v="None" />
    <tag k="r_neighbor_id" v="None" />
    <nd ref="70" />
    <nd ref="71" />
    <nd ref="72" />
    <nd ref="73" />
    <nd ref="74" />
    <nd ref="75" />
    <nd ref="76" />
    <nd ref="77" />
    <nd ref="78" />
    <nd ref="79" />
    <tag k="predecessor" v="9600100" />
    <tag k="successor" v="9600102" />
  </way>
  <way lane_id="9600102">
    <tag k="has_traffic_control" v="False" />
    <tag k="turn_direction" v="NONE" />
    <tag k="is_intersection" v="False" />
    <tag k="l_neighbor_id" v="None" />
    <tag k="r_neighbor_id" v="None" />
    <nd ref="80" />
    <nd ref="81" />
    <nd ref="82" />
    <nd ref="83" />
    <nd ref="84" />
    <nd ref="85" />
    <nd ref="86" />
    <nd ref="87" />
    <nd ref="88" />
    <nd ref="89" />
    <tag k="predecessor" v="9600101" />
    <tag k="successor" v="9600103" />
  </way>
  <way lane_id="9600103">
    <tag k="has_traffic_control" v="True" />
    <tag k="turn_direction" v="NONE" />
    <tag k="is_intersection" v="True" />
    <tag k="l_neighbor_id" v="None" />
    <tag k="r_neighbor_id" v="None" />
    <nd ref="90" />
    <nd ref="91" />
    <nd ref="92" />
    <nd ref="93" />
    <nd ref="94" />
    <nd ref="95" />
    <nd ref="96" />
    <nd ref="97" />
    <nd ref="98" />
    <nd ref="99" />
    <tag k="predecessor" v="9600102" />
    <tag k="successor" v="9600104" />
  </way>
  <way lane_id="9600104">
    <tag k="has_traffic_control" v="False" />
    <tag k="turn_direction" v="NONE" />
    <tag k="is_intersection" v="False" />
    <tag k="l_neighbor_id" v="None" />
    <tag k="r_neighbor_id" v="None" />
    <nd ref="100" />
    <nd ref="101" />
    <nd ref="102" />
    <nd ref="103" />
    <nd ref="104" />
    <nd ref="105" />
    <nd ref="106" />
    <nd ref="107" />
    <nd ref="108" />
    <nd ref="109" />
    <tag k="predecessor" v="9600103" />
    <tag k="successor" v="9600105" />
  </way>
  <way lane_id="9600105">
    <tag k="has_traffic_control" v="False" />
    <tag k="turn_direction" v="NONE" />
    <tag k="is_intersection" v="False" />
    <tag k="l_neighbor_id" v="None" />
    <tag k="r_neighbor_id" v="None" />
    <nd ref="110" />
    <nd ref="111" />
    <nd ref="112" />
    <nd ref="113" />
    <nd ref="114" />
    <nd ref="115" />
    <nd ref="116" />
    <nd ref="117" />
    <nd ref="118" />
    <nd ref="119" />
    <tag k="predecessor" v="9600104" />
  </way>
  <way lane_id="9600900">
    <tag k="has_traffic_control" v="True" />
    <tag k="turn_direction" v="RIGHT" />
    <tag k="is_intersection" v="True" />
    <tag k="l_neighbor_id" v="None" />
    <tag k="r_neighbor_id" v="None" />
    <nd ref="120" />
    <nd ref="121" />
    <nd ref="122" />
    <nd ref="123" />
    <tag k="predecessor" v="9600002" />
  </way>
</ArgoverseVectorMap>
